"""Servo identification end to end: the twin served with KNOWN_SERVO, the excitation
streamed and logged over Zenoh (`excite`), the fit written into a copy of the nominal config
(`servo RUN`); bad logs are refused with one line and leave the config untouched."""

import shutil

import pytest

from benchmarks.calib import KNOWN_SERVO, served_twin
from tests.calibration.cal_helpers import run_cli
from twin.cell import load_cell

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def run_dir(cells, tmp_path_factory):
    d = tmp_path_factory.mktemp("servo-run")
    with served_twin(cells["servo"], d / "twin.log") as ep:
        r = run_cli("excite", "--connect", ep, "--out", d / "servo_log.npz")
    assert r.returncode == 0, r.stderr
    return d


def test_identification_recovers_the_twins_servo_within_10_percent(run_dir, cells, tmp_path):
    cell = tmp_path / "cell.yaml"
    shutil.copy(cells["nominal"], cell)
    r = run_cli("servo", run_dir, "--cell", cell)
    assert r.returncode == 0, r.stderr
    got = load_cell(cell).servo
    assert set(got) == set(KNOWN_SERVO)
    for name, known in KNOWN_SERVO.items():
        g = got[name]
        assert g.model == known.model, name
        for k in ("delay_s", "wn", "zeta"):
            assert getattr(g, k) == pytest.approx(getattr(known, k), rel=0.10), (name, k)
    assert len(list(tmp_path.glob("cell.yaml.bak-*"))) == 1
    for f in ("servo.md", "servo.png", "servo.json"):
        assert (run_dir / f).stat().st_size > 0
    md = (run_dir / "servo.md").read_text()
    assert "| shoulder_lift | second_order |" in md


@pytest.mark.parametrize(
    "content",
    [b"", b"not a zip file at all", b"PK\x03\x04" + b"\x00" * 40],
    ids=["empty", "garbage", "truncated-zip"],
)
def test_corrupt_or_empty_log_one_line_exit_2_config_untouched(content, cells, tmp_path):
    cell = tmp_path / "cell.yaml"
    shutil.copy(cells["nominal"], cell)
    before = cell.read_bytes()
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "servo_log.npz").write_bytes(content)
    r = run_cli("servo", tmp_path / "run", "--cell", cell)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "servo_log.npz" in lines[0]
    assert "Traceback" not in r.stderr
    assert cell.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cell.yaml", "run"]


def test_log_with_missing_arrays_refused(run_dir, cells, tmp_path):
    import numpy as np

    z = dict(np.load(run_dir / "servo_log.npz"))
    del z["left.meas_q"]
    (tmp_path / "run").mkdir()
    np.savez(tmp_path / "run" / "servo_log.npz", **z)
    cell = tmp_path / "cell.yaml"
    shutil.copy(cells["nominal"], cell)
    r = run_cli("servo", tmp_path / "run", "--cell", cell)
    assert r.returncode == 2 and "missing array" in r.stderr
    assert cell.read_bytes() == cells["nominal"].read_bytes()
