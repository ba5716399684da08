"""Checks of a suite task in the twin: loads (task checks), compiles with the cell, needs
reorientation, and the object rests (a short physics settle leaves it where it was)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from twin.poses import pose_error
from twin.task import ANGLE_TOL_DEG, POS_TOL_M, Task, load_task

REST_S = 0.5  #: [s] physics settle in the twin
REST_TOL_M = 0.003  #: [m] object displacement allowed while settling
REST_TOL_DEG = 2.0  #: [deg] object rotation allowed while settling
MIN_REORIENT_DEG = 90.0


@dataclass(frozen=True)
class RestResult:
    moved_m: float  #: [m] displacement of the object after REST_S
    turned_deg: float  #: [deg] rotation of the object after REST_S

    @property
    def ok(self) -> bool:
        return self.moved_m <= REST_TOL_M and self.turned_deg <= REST_TOL_DEG


def rest_check(
    task: Task | str | Path, seconds: float = REST_S, at_target: bool = False
) -> RestResult:
    """Run the twin (arms holding home) for `seconds` and measure how far the object moved
    (at_target: from the task's target pose instead of its initial one)."""
    from twin.sim import Twin

    twin = Twin(task)
    if at_target:
        twin.set_object_pose(twin.scene.task.T_world_object_target)
    return _settle(twin, seconds)


def _settle(twin, seconds: float = REST_S) -> RestResult:
    """How far the twin's object moves from where it is in `seconds` of physics."""
    T0 = twin.object_pose()
    twin.step(int(round(seconds / twin.dt)))
    return RestResult(*pose_error(twin.object_pose(), T0))


def check_task(path: str | Path, settle: bool = True) -> list[str]:
    """Problems of one task (empty: it passes). A file the loader refuses raises TaskError."""
    from twin.scene import build_scene

    task = load_task(path)
    problems = []
    build_scene(task)  # compiles cell + task
    if task.reorientation_deg < MIN_REORIENT_DEG:
        problems.append(f"reorientation {task.reorientation_deg:.1f} deg < {MIN_REORIENT_DEG}")
    if task.difficulty not in ("easy", "medium", "hard", "unspecified"):  # a tier if it has one
        problems.append(f"difficulty '{task.difficulty}' is not easy|medium|hard")
    if settle:
        r = rest_check(task)
        if not r.ok:
            problems.append(
                f"object does not rest: moved {r.moved_m * 1000:.1f} mm, "
                f"turned {r.turned_deg:.1f} deg in {REST_S} s"
            )
        problem = pose_problem(task)
        if problem:
            problems.append(problem)
    return problems


#: [m] the deepest the object may start in a fixture or the table (contact margins, a
#: rounded pose); deeper is a pose no real object can be in
PENETRATION_TOL_M = 0.005


def penetration(twin) -> tuple[float, str]:
    """(depth [m], what) of the deepest overlap of the twin's object, where it is now, with
    anything else in the cell (0 and "" when none): from the twin's contacts."""
    from twin.scene import geom_label

    d = twin.data
    obj = set(int(g) for g in twin.scene.object_geoms)
    depth, what = 0.0, ""
    for c in d.contact[: d.ncon]:
        g1, g2 = int(c.geom1), int(c.geom2)
        if (g1 in obj) == (g2 in obj) or -float(c.dist) <= depth:
            continue
        depth, what = -float(c.dist), geom_label(twin.model, g2 if g1 in obj else g1)
    return depth, what


def pose_problem(task: Task) -> str:
    """'' when both of the task's poses are ones the object can be in and its target is one
    it rests at, else the first problem in one line: the object inside a fixture or the
    table at either pose (deeper than PENETRATION_TOL_M), then target_rest_problem. One
    twin serves the three checks."""
    from twin.sim import Twin

    twin = Twin(task)
    for at_target, label in ((False, "initial"), (True, "target")):
        if at_target:
            twin.set_object_pose(twin.scene.task.T_world_object_target)
        depth, what = penetration(twin)
        if depth > PENETRATION_TOL_M:
            return (
                f"the {label} pose puts the object {depth * 1000:.0f} mm into '{what}' "
                f"(it must rest on a surface, not inside it; {PENETRATION_TOL_M * 1000:.0f} mm "
                f"allowed)"
            )
    return target_rest_problem(task, twin)


def target_rest_problem(task: Task, twin=None) -> str:
    """'' when the object set down at the task's target pose stays within the task's
    tolerances of it (POS_TOL_M, ANGLE_TOL_DEG) over REST_S of physics, else one line
    saying how far it falls or turns: a target in the air, tilted off its faces or inside a
    fixture is one that no release can meet. twin: one whose object is at the target, at
    rest, the arms at home (default: a new one)."""
    r = rest_check(task, at_target=True) if twin is None else _settle(twin)
    if r.moved_m <= POS_TOL_M and r.turned_deg <= ANGLE_TOL_DEG:
        return ""
    return (
        f"the target pose is not a resting pose: the object set down there moves "
        f"{r.moved_m * 1000:.0f} mm and turns {r.turned_deg:.0f} deg in {REST_S} s "
        f"(the task allows {POS_TOL_M * 1000:.0f} mm and {ANGLE_TOL_DEG:.0f} deg; a target "
        f"must rest on a surface)"
    )
