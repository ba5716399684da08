"""The generated reorientation suite (mjcf/tasks/suite, python -m twin.suite)."""

import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

import twin.suite.generate as generate_mod
from tests.twin.model_arrays import model_diffs
from twin.cell import load_cell
from twin.scene import build_scene
from twin.suite.checks import REST_TOL_M, rest_check
from twin.suite.generate import (
    HANDOVER_MARGIN_M,
    PER_TIER,
    REACH_M,
    SHOULDER_Z,
    SUITE_DIR,
    TIERS,
    draw_task,
    generate,
    suite_paths,
)
from twin.task import load_task

ROOT = Path(__file__).resolve().parents[2]
#: a sample that draws quickly: one per tier, primitives and STL meshes
SAMPLE = [("easy", 9), ("medium", 4), ("hard", 6)]
PATHS = suite_paths()


@pytest.fixture(scope="module")
def tasks():
    return [load_task(p) for p in PATHS]


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_same_seed_same_bytes_and_the_committed_models(tmp_path, monkeypatch):
    """The generator (MjSpec) draws the committed tasks: its own model of each task is the
    committed file's model exactly; the file it writes (MjSpec's XML: 6 digits of the
    normalised quaternions) compiles to it within 1e-6. The committed files are the text of
    the earlier writer, kept: the same models."""
    names = [f"suite_{t}_{i:02d}" for t, i in SAMPLE]
    specs = {}
    text = generate_mod.task_text

    def keep(spec, header):
        specs[spec.modelname] = spec.copy().compile()
        return text(spec, header)

    monkeypatch.setattr(generate_mod, "task_text", keep)
    a, b = tmp_path / "a", tmp_path / "b"
    generate(seed=0, out=a, names=names, log=None)
    generate(seed=0, out=b, names=names, log=None)
    fa, fb = _files(a), _files(b)
    assert fa == fb
    assert any(k.endswith(".stl") for k in fa)  # the sample has mesh parts
    for rel, data in fa.items():
        if rel.endswith(".stl"):
            assert (SUITE_DIR / rel).read_bytes() == data, rel
    for name in names:
        committed = mujoco.MjModel.from_xml_path(str(SUITE_DIR / f"{name}.xml"))
        assert model_diffs(specs[name], committed) == [], name
        written = mujoco.MjModel.from_xml_path(str(a / f"{name}.xml"))
        assert model_diffs(written, committed, tol=1e-6) == [], name


def test_other_seed_differs():
    for tier, i in SAMPLE[:2]:
        assert draw_task(tier, i, seed=0).xml != draw_task(tier, i, seed=1).xml


def test_sixty_tasks_by_tier(tasks):
    assert len(tasks) == 3 * PER_TIER == 60
    for tier in TIERS:
        got = [t for t in tasks if t.difficulty == tier]
        assert len(got) == PER_TIER
        assert all(t.name.startswith(f"suite_{tier}_") for t in got)
    text = {t.spec_xml.split('name="family" data="')[1].split('"')[0] for t in tasks}
    assert {"cup", "mug", "bottle", "t_brick", "l_brick", "bridge", "box"} <= text
    assert {"mesh_rock", "mesh_wedge", "mesh_chevron"} <= text
    assert load_task("suite_hard_07").path == SUITE_DIR / "suite_hard_07.xml"  # by name


def test_every_task_reorients_and_stays_reachable(tasks):
    cell = load_cell()
    shoulders = [np.asarray(cell.arms[a].base_pos) + [0, 0, SHOULDER_Z] for a in cell.arms]
    for t in tasks:
        assert t.reorientation_deg >= 90.0, t.name
        for T in (t.T_world_object_init, t.T_world_object_target):
            assert all(np.linalg.norm(T[:3, 3] - s) <= REACH_M for s in shoulders), t.name
        assert 0.02 < t.object_mass < 1.0, t.name


def test_every_task_compiles_and_leaves_the_handover_region_free(tasks):
    cell = load_cell()
    lo = cell.handover_center - cell.handover_half_size - HANDOVER_MARGIN_M
    hi = cell.handover_center + cell.handover_half_size + HANDOVER_MARGIN_M
    for t in tasks:
        sc = build_scene(t)
        m = sc.model
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        for g in sc.scene_geoms:
            if m.geom(g).name == "table":
                continue
            # world AABB of the fixture geom from its local AABB and pose
            c = d.geom_xpos[g] + d.geom_xmat[g].reshape(3, 3) @ m.geom_aabb[g, :3]
            h = np.abs(d.geom_xmat[g].reshape(3, 3)) @ m.geom_aabb[g, 3:]
            inside = np.all(c + h > lo) and np.all(c - h < hi)
            assert not inside, f"{t.name}: {m.geom(g).name} in the handover region"


def test_meshes_are_closed_convex_stl():
    stls = sorted((SUITE_DIR / "meshes").glob("suite_*.stl"))
    assert len(stls) >= 18
    for p in stls:
        mesh = trimesh.load(p, file_type="stl")
        assert mesh.is_watertight and mesh.volume > 0, p
        assert abs(mesh.convex_hull.volume - mesh.volume) < 1e-9 + 1e-6 * mesh.volume, p


@pytest.mark.parametrize("tier,i", [("easy", 2), ("medium", 0), ("medium", 15), ("hard", 5)])
def test_sample_rests_in_the_twin(tier, i):
    r = rest_check(PATHS[TIERS.index(tier) * PER_TIER + i])
    assert r.ok, r


def test_rest_check_catches_a_floating_object(tmp_path):
    src = SUITE_DIR / "suite_easy_04.xml"
    task = load_task(src)
    p0 = task.T_world_object_init[:3, 3]
    text = src.read_text()
    body = text.split('<body name="object" pos="')[1].split('"')[0]
    lifted = " ".join(f"{v:.6g}" for v in (p0 + [0, 0, 0.03]))
    bad = tmp_path / "floating.xml"
    bad.write_text(
        text.replace(f'<body name="object" pos="{body}"', f'<body name="object" pos="{lifted}"')
    )
    r = rest_check(bad)
    assert not r.ok and r.moved_m > 5 * REST_TOL_M


def _floating_target(tmp_path, dz: float) -> Path:
    """The cup task with its target raised by dz [m] (the object would rest dz lower)."""
    text = (ROOT / "mjcf" / "tasks" / "cup.xml").read_text()
    pos = text.split('<body name="target" mocap="true" pos="')[1].split('"')[0]
    x, y, z = (float(v) for v in pos.split())
    p = tmp_path / f"cup_target_{round(dz * 1000):+d}mm.xml"
    p.write_text(text.replace(f'pos="{pos}"', f'pos="{x} {y} {z + dz}"'))
    return p


def test_target_rest_check_refuses_a_target_in_the_air_and_keeps_the_suite(tmp_path):
    from twin.suite.checks import target_rest_problem

    assert target_rest_problem(load_task("cup")) == ""
    assert target_rest_problem(load_task(PATHS[TIERS.index("hard") * PER_TIER + 5])) == ""
    # 10 mm above the table: it drops within the task's 20 mm, so the task stands
    assert target_rest_problem(load_task(_floating_target(tmp_path, 0.010))) == ""
    problem = target_rest_problem(load_task(_floating_target(tmp_path, 0.040)))
    assert problem.startswith("the target pose is not a resting pose: the object set down there")
    moved_mm = float(problem.split(" moves ")[1].split(" mm")[0])
    assert 37 <= moved_mm <= 43, problem  # the 40 mm it was raised, give or take the contact


def test_a_pose_inside_the_table_is_refused_with_its_depth(tmp_path):
    from twin.suite.checks import pose_problem

    assert pose_problem(load_task("cup")) == ""
    sunk = load_task(_floating_target(tmp_path, -0.020))  # the target 20 mm into the table
    problem = pose_problem(sunk)
    assert problem.startswith("the target pose puts the object 20 mm into 'table'"), problem


def test_plan_and_check_cli_refuse_a_target_in_the_air_in_one_line(tmp_path):
    from planner.api import plan
    from twin.task import TaskError

    bad = _floating_target(tmp_path, 0.040)
    with pytest.raises(TaskError, match="not a resting pose"):
        plan(bad)  # before any selection
    ok = ROOT / "mjcf" / "tasks" / "cup.xml"
    r = subprocess.run(
        [sys.executable, "-m", "twin.suite", "check", str(bad), str(ok)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1, r.stderr
    bad_lines = [ln for ln in r.stdout.splitlines() if ln.startswith(str(bad))]
    assert any("not a resting pose" in ln for ln in bad_lines), r.stdout
    assert not any(ln.startswith(str(ok)) for ln in r.stdout.splitlines()), r.stdout
    assert "1/2 tasks pass" in r.stdout and "Traceback" not in r.stderr


def test_check_cli_bad_folder_one_line_exit_2(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "twin.suite", "check", str(tmp_path / "none"), "--no-settle"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "no such task file or folder" in lines[0]
    assert "Traceback" not in r.stderr
