"""Joint servos: a 0.5 rad step within the velocity limit; home held against gravity."""

import numpy as np
import pytest

from twin.cell import UR12E_VMAX
from twin.sim import Twin


@pytest.fixture(scope="module")
def twin():
    return Twin("cup")


@pytest.mark.parametrize("arm", ["left", "right"])
@pytest.mark.parametrize("joint", range(6))
def test_step_tracks_without_exceeding_velocity_limit(twin, arm, joint):
    twin.reset()
    twin.step(25)
    q_goal = twin.get_q(arm)
    q_goal[joint] += 0.5
    twin.command(arm, q_goal)
    v_peak, overshoot = 0.0, 0.0
    for _ in range(750):  # 1.5 s
        twin.step()
        v_peak = max(v_peak, abs(twin.get_qd(arm)[joint]))
        overshoot = max(overshoot, twin.get_q(arm)[joint] - q_goal[joint])
    assert v_peak <= UR12E_VMAX[joint], f"peak {v_peak:.3f} > limit {UR12E_VMAX[joint]}"
    assert v_peak > 0.3 * UR12E_VMAX[joint]  # it actually moved briskly
    assert abs(twin.get_q(arm)[joint] - q_goal[joint]) < 1e-3
    assert overshoot < 2e-3


def test_home_held_against_gravity(twin):
    twin.reset()
    twin.step(1000)  # 2 s
    for arm in ("left", "right"):
        err = np.abs(twin.get_q(arm) - twin.scene.cell.home(arm)).max()
        assert err < 1e-3, f"{arm} drifted {err:.2e} rad from home"


def test_held_pose_against_gravity_away_from_home(twin):
    """Arm stretched out horizontally (largest gravity torque) still held within 1 mrad."""
    twin.reset()
    q = np.array([0.0, 0.0, 0.0, -np.pi / 2, -np.pi / 2, 0.0])
    twin.set_q("left", q)
    twin.step(1000)
    assert np.abs(twin.get_q("left") - q).max() < 1e-3


def test_streamed_ramp_ends_each_period_at_its_setpoint(twin):
    """servoJ's t = 2 ms: a setpoint is where the joint is at the end of its period. A wrist
    streamed at 2.9 rad/s (0.95 x its limit) with its velocity as feed-forward ends every
    period within 0.1 mrad of that period's setpoint once on speed (0.6 mrad while
    accelerating at 3.6 rad/s^2) (given the setpoint as
    the reference at the period's start, it ended one period ahead: 5.8 mrad)."""
    twin.reset()
    twin.step(25)
    arm, j, v, dt = "left", 5, 2.9, twin.dt
    q = twin.get_q(arm)
    qd = np.zeros(6)
    errs = []
    for k in range(1, 600):
        vk = v * min(1.0, k / 400)  # 0.8 s ramp to speed (3.6 rad/s^2), then constant
        qd[j] = vk
        q[j] += vk * dt
        twin.command(arm, q, qd)
        twin.step()
        errs.append(abs(twin.get_q(arm)[j] - q[j]))
    assert max(errs[450:]) < 1e-4, f"{max(errs[450:]) * 1000:.2f} mrad"
    assert max(errs) < 6e-4, f"{max(errs) * 1000:.2f} mrad during the ramp"
