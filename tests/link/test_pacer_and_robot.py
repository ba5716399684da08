"""The Pacer on a fake clock, and the UR12e description read from the MJCF."""

import numpy as np
import pytest

from link.robot import RobotDescriptionError, read_description, ur12e
from link.robot_side import Pacer
from tests.mocks.fake_arm import FakeClock


def test_pacer_deadlines_are_drift_free_and_it_reanchors_when_hopelessly_late():
    clock = FakeClock(10.0)
    p = Pacer(0.002, max_late=5, clock=clock, sleep=clock.sleep)
    for k in range(1, 4):
        clock.advance(0.0005)  # work of the period
        assert p.wait() == 0.0 and clock.t == pytest.approx(10.0 + k * 0.002)
    clock.advance(0.003)  # one overrun: late, but within max_late: no re-anchoring
    assert p.wait() == pytest.approx(0.001) and p.overruns == 0
    clock.advance(0.05)  # far behind: re-anchor instead of bursting
    assert p.wait() > 5 * 0.002 and p.overruns == 1
    t0 = clock.t
    assert p.wait() == 0.0 and clock.t == pytest.approx(t0 + 0.002)


def test_the_ur12e_description_holds_the_published_numbers():
    d = ur12e()
    assert d.joint_names == (
        "shoulder_pan",
        "shoulder_lift",
        "elbow",
        "wrist_1",
        "wrist_2",
        "wrist_3",
    )
    deg = np.degrees(d.vmax)
    np.testing.assert_allclose(deg, [120, 120, 180, 180, 180, 180], rtol=0, atol=1e-9)
    np.testing.assert_allclose(d.effort, [330, 330, 150, 54, 54, 54])
    np.testing.assert_allclose(
        d.q_max, [2 * np.pi, 2 * np.pi, np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi]
    )
    np.testing.assert_array_equal(d.q_min, -d.q_max)
    np.testing.assert_allclose(d.dh_d, [0.1807, 0, 0, 0.17415, 0.11985, 0.11655], atol=1e-12)
    np.testing.assert_allclose(d.dh_a, [0, -0.6127, -0.57155, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(d.dh_alpha, np.pi * np.array([0.5, 0, 0, 0.5, -0.5, 0]), atol=1e-12)
    assert not d.vmax.flags.writeable  # one source: nobody edits it in place


def test_twin_and_protocol_use_the_description():
    from link import protocol as P
    from twin import cell

    lim = P.ur12e_limits()
    d = ur12e()
    np.testing.assert_array_equal(lim.vmax, d.vmax)
    np.testing.assert_array_equal(cell.UR12E_VMAX, d.vmax)
    np.testing.assert_array_equal(cell.UR12E_Q_MIN, d.q_min)
    assert cell.JOINT_NAMES == d.joint_names


def test_the_velocity_feedforward_ranges_match_the_speed_limits():
    import mujoco

    m = mujoco.MjModel.from_xml_path(ur12e().source)
    for j, name in enumerate(ur12e().joint_names):
        lo, hi = m.actuator(f"{name}_vel").ctrlrange
        assert -lo == hi == ur12e().vmax[j], name


def test_a_model_without_speed_limits_is_a_clear_error(tmp_path):
    src = open(ur12e().source).read()
    start = src.index("<custom>")
    end = src.index("</custom>") + len("</custom>")
    bad = tmp_path / "ur12e.xml"
    bad.write_text(src[:start] + src[end:])
    with pytest.raises(RobotDescriptionError, match="ur12e_velocity_limit"):
        read_description(bad)
