"""One-arm direct pick-and-place check on tasks whose answer is known by construction."""

import subprocess
import sys
from pathlib import Path

import pytest

from planner.direct import DirectConfig, DirectResult, check_direct, markdown, summarize

ROOT = Path(__file__).resolve().parents[2]
CFG = DirectConfig(n_candidates=300)

# a 50 x 50 x 80 mm box on a thin post, to be placed on another post turned 90 deg about z:
# a top grasp works at both ends with a small wrist turn
STANDS = (
    '<geom name="post0" type="cylinder" pos="-0.2 0.5 0.095" size="0.015 0.095"/>'
    '<geom name="post1" type="cylinder" pos="0.2 0.5 0.095" size="0.015 0.095"/>'
)
OBJECT = (
    '<body name="object" pos="-0.2 0.5 0.2305"><freejoint/>'
    '<geom type="box" size="0.025 0.025 0.04" density="500"/></body>'
)
TARGET = '<body name="target" mocap="true" pos="0.2 0.5 0.2305" quat="0.7071068 0 0 0.7071068"/>'
# the same target inside a closed cage 5 mm larger than the box: no gripper gets in
CAGE = "".join(
    f'<geom name="cage{i}" type="box" pos="{p}" size="{s}"/>'
    for i, (p, s) in enumerate(
        [
            ("0.235 0.5 0.2305", "0.005 0.04 0.05"),
            ("0.165 0.5 0.2305", "0.005 0.04 0.05"),
            ("0.2 0.535 0.2305", "0.04 0.005 0.05"),
            ("0.2 0.465 0.2305", "0.04 0.005 0.05"),
            ("0.2 0.5 0.2805", "0.04 0.04 0.005"),
        ]
    )
)


def _task(tmp_path, name, extra=""):
    p = tmp_path / f"{name}.xml"
    p.write_text(
        f'<mujoco><custom><text name="difficulty" data="easy"/></custom><worldbody>{STANDS}'
        f"{extra}{OBJECT}{TARGET}</worldbody></mujoco>"
    )
    return p


def test_free_space_yaw_is_direct(tmp_path):
    r = check_direct(_task(tmp_path, "free"), CFG)
    assert r.verdict == "direct"
    assert r.n_grasps > 0 and r.ends_graspable
    assert max(r.feasible_grasps.values()) > 0
    assert 0 < r.cost_l1_rad < CFG.costly_l1_rad
    assert not r.hard_for_direct


def test_caged_target_is_infeasible(tmp_path):
    r = check_direct(_task(tmp_path, "caged", CAGE), CFG)
    assert r.verdict == "infeasible" and r.hard_for_direct
    assert r.cost_l1_rad is None
    assert max(r.pick_grasps.values()) > 0  # the pick alone is fine
    assert max(r.place_grasps.values()) == 0  # nothing enters the cage
    assert not r.ends_graspable
    assert all(r.lost[a]["place_collision"] + r.lost[a]["place_ik"] == r.n_grasps for a in r.lost)


def test_summary_counts():
    rows = [
        DirectResult("a", "easy", 5, {}, {}, verdict="direct", cost_l1_rad=2.0),
        DirectResult("b", "easy", 5, {}, {}, verdict="costly", cost_l1_rad=7.0),
        DirectResult("c", "hard", 5, {}, {}, verdict="infeasible"),
        DirectResult("d", "hard", 0, {}, {}, verdict="infeasible"),
    ]
    s = summarize(rows)
    assert (s["infeasible"], s["costly"], s["direct"]) == (2, 1, 1)
    assert s["infeasible_or_costly_frac"] == 0.75
    assert s["tiers"]["easy"]["infeasible_or_costly_frac"] == 0.5
    assert s["tiers"]["hard"]["infeasible_or_costly_frac"] == 1.0
    assert s["median_feasible_cost_l1_rad"] == 4.5


@pytest.mark.parametrize("arg", ["nowhere.xml", "--suite=/nonexistent_folder"])
def test_bad_input_one_line_exit_2(tmp_path, arg):
    out = tmp_path / "res"
    r = subprocess.run(
        [sys.executable, "-m", "planner.direct", arg, "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert not out.with_suffix(".json").exists()


def test_markdown_has_a_row_per_task(tmp_path):
    r = check_direct(_task(tmp_path, "free"), CFG)
    payload = {
        "command": "x",
        "date": "d",
        "machine": "m",
        "wall_s": 1.0,
        "config": {"pregrasp_offset": 0.1, "n_candidates": 300, "costly_l1_rad": 6.0},
        "summary": summarize([r]),
        "rows": [{"name": r.task, **{k: v for k, v in vars(r).items() if k != "task"}}],
    }
    md = markdown(payload)
    assert "| free | " in md and "direct" in md


# the box's post topped by a plate 2 mm wider than the box on each side: a grasp low on the
# box is free with the fingers open (outside the plate) and not once they close on the box
PLATE = '<geom name="plate" type="box" pos="-0.2 0.5 0.1855" size="0.027 0.027 0.005"/>'


def test_a_pick_whose_pads_close_into_the_support_is_not_free(tmp_path):
    p = _task(tmp_path, "plate", PLATE)
    closed = check_direct(p, CFG)
    open_only = check_direct(p, DirectConfig(n_candidates=300, check_closed=False))
    assert open_only.n_grasps == closed.n_grasps
    for arm in ("left", "right"):
        assert closed.pick_grasps[arm] <= open_only.pick_grasps[arm]
    lost = sum(open_only.pick_grasps[a] - closed.pick_grasps[a] for a in ("left", "right"))
    assert lost > 0, (open_only.pick_grasps, closed.pick_grasps)
    assert sum(closed.pick_grasps.values()) > 0  # higher grasps stay free
