"""Base-to-base registration end to end: the twin served with the right base displaced, the
pairs collected over Zenoh (`collect --auto`), solved into a copy of the nominal config."""

import json
import shutil

import numpy as np
import pytest

from benchmarks.calib import served_twin
from calibration.rigid import rot_deg
from tests.calibration.cal_helpers import run_cli
from twin.cell import load_cell

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def twin(cells, tmp_path_factory):
    log = tmp_path_factory.mktemp("twin") / "twin.log"
    with served_twin(cells["true"], log) as ep:
        yield ep


@pytest.fixture(scope="module")
def pairs(twin, cells, tmp_path_factory):
    out = tmp_path_factory.mktemp("reg") / "pairs.json"
    r = run_cli(
        "collect",
        "--connect",
        twin,
        "--cell",
        cells["nominal"],
        "--auto",
        cells["true"],
        "--out",
        out,
        "--settle",
        "0.15",
    )
    assert r.returncode == 0, r.stderr
    assert "point 27/27" in r.stdout and "27 pairs" in r.stdout
    return out


def pose_error(cell_path, cells) -> tuple[float, float]:
    a = load_cell(cell_path).T_world_base("right")
    b = load_cell(cells["true"]).T_world_base("right")
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3])), rot_deg(a[:3, :3] @ b[:3, :3].T)


def solve_copy(pairs_path, cells, tmp_path, *extra):
    cell = tmp_path / "cell.yaml"
    shutil.copy(cells["nominal"], cell)
    return cell, run_cli("solve", pairs_path, "--cell", cell, *extra)


def edited_pairs(pairs, tmp_path, edit) -> str:
    doc = json.loads(pairs.read_text())
    edit(doc["pairs"])
    p = tmp_path / "pairs.json"
    p.write_text(json.dumps(doc))
    return p


def test_noise_free_recovers_the_displacement(pairs, cells, tmp_path):
    cell, r = solve_copy(pairs, cells, tmp_path)
    assert r.returncode == 0, r.stderr
    dpos, drot = pose_error(cell, cells)
    assert dpos < 1e-3 and drot < 0.1, (dpos, drot)
    # the correction is the full displacement (a few cm, a few degrees), not a small tweak
    nominal = load_cell(cells["nominal"]).T_world_base("right")
    assert np.linalg.norm(load_cell(cell).T_world_base("right")[:3, 3] - nominal[:3, 3]) > 0.03
    backups = list(tmp_path.glob("cell.yaml.bak-*"))
    assert len(backups) == 1 and backups[0].read_bytes() == cells["nominal"].read_bytes()
    for name in ("registration.md", "registration.png", "registration.json"):
        assert (pairs.parent / name).stat().st_size > 0
    assert "| 27 |" in (pairs.parent / "registration.md").read_text()


def test_one_mm_noise_within_3mm_half_degree(pairs, cells, tmp_path):
    """1 mm RMS measurement noise on every point of both arms (seeded)."""
    rng = np.random.default_rng(0)

    def noisy(ps):
        for p in ps:
            for a in ("left", "right"):
                p[a]["p_base"] = list(np.add(p[a]["p_base"], rng.normal(0, 1e-3 / 3**0.5, 3)))

    cell, r = solve_copy(edited_pairs(pairs, tmp_path, noisy), cells, tmp_path)
    assert r.returncode == 0, r.stderr
    dpos, drot = pose_error(cell, cells)
    assert dpos < 3e-3 and drot < 0.5, (dpos, drot)


def test_an_outlier_point_is_rejected(pairs, cells, tmp_path):
    def mis_touch(ps):
        ps[12]["right"]["p_base"] = list(np.add(ps[12]["right"]["p_base"], [0.0, 0.025, 0.0]))

    cell, r = solve_copy(edited_pairs(pairs, tmp_path, mis_touch), cells, tmp_path)
    assert r.returncode == 0, r.stderr
    assert "pair 13 rejected as an outlier" in r.stdout
    dpos, drot = pose_error(cell, cells)
    assert dpos < 1e-3 and drot < 0.1


def test_collinear_points_give_a_clear_error_and_no_change(pairs, cells, tmp_path):
    # the pairs whose targets lie on one line (x = y = the grid's middle) plus copies of it
    def collinear(ps):
        line = [
            p
            for p in ps
            if abs(p["target_world"][0]) < 1e-9 and abs(p["target_world"][1] - 0.45) < 1e-9
        ]
        assert len(line) == 3
        ps[:] = line + line

    cell, r = solve_copy(edited_pairs(pairs, tmp_path, collinear), cells, tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "near collinear" in lines[0] and "unchanged" in lines[0]
    assert cell.read_bytes() == cells["nominal"].read_bytes()
    assert not list(tmp_path.glob("cell.yaml.bak-*"))


def test_guided_mode_records_on_enter(twin, cells, tmp_path):
    """Enter records (both arms standing still), s skips, q finishes; progress printed."""
    out = tmp_path / "guided.json"
    r = run_cli(
        "collect",
        "--connect",
        twin,
        "--cell",
        cells["nominal"],
        "--out",
        out,
        "--points",
        "4",
        stdin="\ns\n\nq\n",
    )
    assert r.returncode == 0, r.stderr
    assert "point 1/4" in r.stdout and "point 4/4" in r.stdout
    assert r.stdout.count("recorded") == 2 and "2 pairs" in r.stdout
    doc = json.loads(out.read_text())
    assert len(doc["pairs"]) == 2 and doc["tool_flange"]["left"] == [0.0, 0.0, 0.25]


def test_no_robot_answering(cells, tmp_path):
    from executor.procs import free_port

    r = run_cli("collect", "--connect", f"tcp/127.0.0.1:{free_port()}", "--out", tmp_path / "p")
    assert r.returncode == 3 and r.stderr.startswith("error:")
