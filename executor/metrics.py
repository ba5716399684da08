"""Run metrics (docs/metrics.md section 2) from an execution result and its plan."""

from __future__ import annotations

import numpy as np

from executor.run import Result
from planner.plan import Plan
from twin.poses import pose_to_T
from twin.task import ANGLE_TOL_DEG, POS_TOL_M  # noqa: F401  (Exec %: within 2 cm, 15 deg)

#: plan metric keys (docs/metrics.md section 1) a plan may carry (printed when present)
PLAN_METRICS = (
    "traj_delta_rad",
    "traj_len_m",
    "dur_s",
    "pk_conf",
    "pl_conf",
    "rg_cost",
    "pk_ca_pct",
    "pl_ca_pct",
    "succ_pct",
    "cf",
    "plan_time_s",
)


def pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(position error [m], angle error [deg]) between two (4, 4) poses."""
    dR = T_a[:3, :3].T @ T_b[:3, :3]
    ang = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1.0, 1.0)))
    return float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])), float(ang)


def goal_pose(plan: Plan, res: Result) -> tuple[np.ndarray | None, str]:
    """The object's goal: the task target the twin reports on world/objects."""
    if res.target is not None:
        return pose_to_T(*res.target), "task target"
    return None, "unknown (no world/objects from the robot side)"


def final_error(plan: Plan, T_final: np.ndarray, goal: np.ndarray) -> tuple[float, float]:
    """(position [m], angle [deg]) of the object's final pose from its goal. A plan made from
    the cameras (settings.perception "cameras") takes the angle modulo the object's
    symmetries: the cameras cannot tell a symmetric object's equivalent poses apart, and the
    planner may have planned from any of them (the object then ends in an equivalent pose,
    the same shape in the same place); a plan from the task file's pose keeps the plain angle."""
    if (plan.settings or {}).get("perception") != "cameras":
        return pose_error(T_final, goal)
    from planner.plan import plan_task
    from twin.perceive_cameras import object_symmetries, pose_errors

    return pose_errors(T_final, goal, object_symmetries(plan_task(plan)))


def _snapshot_pose(res: Result, name: str) -> np.ndarray | None:
    for s in res.snapshots:
        if s.name == name and s.object_pose is not None:
            return pose_to_T(*s.object_pose)
    return None


def failure_note(res: Result, pos_err: float | None, ang_err: float | None) -> str:
    """One line saying why an execution does not count (Exec, docs/metrics.md), "" when it does.

    Aborted: the executor's reason and the phase it stopped in. Completed: how far the object
    ended from its target and, when the place snapshot has it, where it was released and how
    far it moved after the release (tipped, rolled, knocked by the retreat)."""
    if not res.ok:
        where = f" (phase '{res.abort_phase}')" if res.abort_phase else ""
        return f"{res.reason}{where}"
    if res.object_dropped:
        return "object dropped"
    if pos_err is None:
        return "object pose unknown (no world/objects from the robot side)"
    if pos_err <= POS_TOL_M and ang_err <= ANGLE_TOL_DEG:
        return ""
    note = f"object {pos_err * 1000:.0f} mm and {ang_err:.0f} deg from its target"
    T_place, goal = _snapshot_pose(res, "place"), goal_pose(None, res)[0]
    if T_place is not None and goal is not None and res.object_final is not None:
        p_rel, a_rel = pose_error(T_place, goal)
        p_mov, a_mov = pose_error(pose_to_T(*res.object_final), T_place)
        note += (
            f" (released {p_rel * 1000:.0f} mm and {a_rel:.0f} deg from it, then moved "
            f"{p_mov * 1000:.0f} mm and {a_mov:.0f} deg)"
        )
    return note


#: why an execution does not count, by what happened to the object (docs/metrics.md §2)
FAILURE_CLASSES = {
    "missed at the pick": "a pick's grip closed on nothing (the object was pushed or the "
    "grasp missed it)",
    "lost before the handover": "the receiving grip at the handover closed on nothing: the "
    "object left the holding hand on the way",
    "slipped in the hand": "completed, but the object was released away from its target: it "
    "turned or slid in the hand",
    "tipped after the release": "released at its target, then moved off it (tipped, rolled, "
    "knocked by the retreat)",
    "dropped at the handover": "a gripper lost the object during the exchange (the receiving "
    "grip, the holding release)",
    "dropped": "a gripper that should hold the object lost it",
    "tracking abort": "an arm's tracking error passed the executor's limit",
    "other abort": "any other abort (a gripper timeout, the robot side, the machine)",
}


#: why a run got no plan, by the stage and reason that ended it (plan_failure_class)
PLAN_FAILURE_CLASSES = {
    "end not graspable": "a dense exact check (SceneConfig.end_candidates antipodal grasps) "
    "finds no free grasp at the initial pose or the target for either arm, which every "
    "strategy needs (a rarer grasp may still exist)",
    "no pick grasp": "no grasp at the object's initial pose is free and good enough",
    "no place grasp": "no grasp at the target is free, good enough and approachable",
    "no room for the handover": "picks and places exist, but no handover fits both grippers",
    "out of reach": "no arm has an IK solution at the grasp",
    "no feasible tuple": "the selection found none (no more specific reason)",
    "IK in motion": "motion found no free IK branch for a key or pre-pose",
    "motion without a path": "a segment's path search found no path",
    "motion collision": "a straight segment (approach, lift, retreat) collides",
    "motion limits": "a segment's timing could not meet the joint limits, or tracking",
    "rehearsal failed": "every rehearsed tuple lost its object in the twin's physics",
    "other": "any other reason",
}

_PLAN_RULES = (  # (class, substrings of the one-line reason), first match wins
    ("rehearsal failed", ("rehearsal",)),
    ("end not graspable", ("so none found a plan", "this gripper cannot do the task")),
    ("out of reach", ("out of reach of", "out of reach:")),
    ("no pick grasp", ("no pick grasp", "the pick is blocked", "pick grasps have")),
    ("no place grasp", ("no place grasp", "the target at", "place grasps have")),
    ("no room for the handover", ("grippers overlap", "at the regrasp", "handover")),
    ("IK in motion", ("IK branches", "no analytic IK", "out of reach (no analytic")),
    ("motion without a path", ("found no path",)),
    ("motion collision", ("straight move collides",)),
    ("motion limits", ("exceed the limits", "tracking lost")),
    ("no feasible tuple", ("no feasible", "no collision-free combination")),
)


def plan_failure_class(reason: str) -> str:
    """The PLAN_FAILURE_CLASSES key of a run that got no plan, from its one-line reason
    (the selection's, "motion: ...", "rehearsal: ...")."""
    motion = reason.startswith("motion")
    if "lost per filter " in reason:  # the method's modes: the filter stage that lost most
        stage = reason.split("lost per filter ", 1)[1].split()[0]
        use, _, check = stage.partition("_")
        if check == "ik":
            return "out of reach"
        return {"pk": "no pick grasp", "pl": "no place grasp"}.get(use, "no room for the handover")
    for name, keys in _PLAN_RULES:
        if name in ("IK in motion", "motion without a path", "motion collision",
                    "motion limits") and not motion:  # fmt: skip
            continue
        if motion and name in ("out of reach", "no pick grasp", "no place grasp",
                               "no room for the handover", "end not graspable"):  # fmt: skip
            continue
        if any(k in reason for k in keys):
            return name
    return "other"


def failure_class(plan: Plan, res: Result) -> str:
    """The FAILURE_CLASSES key of a failed execution ("" when it counts), from the abort
    reason and the phase it stopped in (by the phase's stage, not its name) or, for a run
    that completed, where the object was released against where it ended."""
    if not res.ok:
        if "tracking error" in res.reason:
            return "tracking abort"
        stage = next((ph.stage for ph in plan.phases if ph.name == res.abort_phase), None)
        if "closed on nothing" in res.reason:
            if stage in ("pick", "repick"):
                return "missed at the pick"
            if stage == "regrasp":
                return "lost before the handover"
            return "dropped"
        if "no longer holds" in res.reason:
            return "dropped at the handover" if stage in ("regrasp", "handover") else "dropped"
        return "other abort"
    if res.object_dropped:
        return "dropped"
    goal = goal_pose(plan, res)[0]
    if goal is None or res.object_final is None:
        return "other abort"
    pos, ang = final_error(plan, pose_to_T(*res.object_final), goal)
    if pos <= POS_TOL_M and ang <= ANGLE_TOL_DEG:
        return ""
    T_place = _snapshot_pose(res, "place")
    if T_place is not None:
        p_rel, a_rel = final_error(plan, T_place, goal)
        if p_rel <= POS_TOL_M and a_rel <= ANGLE_TOL_DEG:
            return "tipped after the release"
    return "slipped in the hand"


def run_metrics(plan: Plan, res: Result) -> dict:
    """metrics.json: the plan's own metrics plus final_pos_err_m, final_angle_err_deg,
    dropped, exec_success, exec_note (why it does not count, one line; "" when it does),
    failure (its FAILURE_CLASSES key, "" when it counts) and execution figures."""
    m = dict(plan.metrics) if isinstance(plan.metrics, dict) else {}
    goal, goal_src = goal_pose(plan, res)
    pos_err = ang_err = None
    if goal is not None and res.object_final is not None:
        pos_err, ang_err = final_error(plan, pose_to_T(*res.object_final), goal)
    success = bool(
        res.ok
        and not res.object_dropped
        and pos_err is not None
        and pos_err <= POS_TOL_M
        and ang_err <= ANGLE_TOL_DEG
    )
    lat = [x for v in res.latency_s.values() for x in v]
    m.update(
        final_pos_err_m=pos_err,
        final_angle_err_deg=ang_err,
        goal=goal_src,
        dropped=bool(res.object_dropped),
        exec_success=success,
        exec_pct=100.0 if success else 0.0,
        exec_note=failure_note(res, pos_err, ang_err),
        failure=failure_class(plan, res),
        completed=res.ok,
        reason=res.reason,
        clock=res.clock,
        stream_time_s=res.stream_time_s,
        wall_time_s=res.wall_time_s,
        max_track_err_rad=res.max_track_err_rad,
        dropped_messages=res.dropped_messages,
        robot_faults=res.faults,
        latency_p50_ms=float(np.median(lat) * 1000) if lat else None,
        object_final_pos=None
        if res.object_final is None
        else list(map(float, res.object_final[0])),
        object_final_quat_wxyz=None
        if res.object_final is None
        else list(map(float, res.object_final[1])),
    )
    return m


def summary_lines(m: dict) -> list[str]:
    head = "completed" if m["completed"] else f"ABORTED: {m['reason']}"
    err = ", ".join(f"{a} {e * 1000:.1f} mrad" for a, e in m["max_track_err_rad"].items())
    lines = [
        f"{head}",
        f"  {m['stream_time_s']:.2f} s streamed in {m['wall_time_s']:.2f} s wall ({m['clock']}); "
        f"max tracking error {err}; invalid messages dropped by the robots "
        f"{m['dropped_messages']}",
    ]
    plan_keys = [k for k in PLAN_METRICS if isinstance(m.get(k), int | float)]
    if plan_keys:
        lines.append("  plan: " + ", ".join(f"{k} {m[k]:.4g}" for k in plan_keys))
    if m["final_pos_err_m"] is not None:
        lines.append(
            f"  object: {m['final_pos_err_m'] * 1000:.1f} mm and "
            f"{m['final_angle_err_deg']:.1f} deg from the goal ({m['goal']}); "
            f"dropped: {'yes' if m['dropped'] else 'no'}; "
            f"exec_success: {'yes' if m['exec_success'] else 'no'}"
        )
    if m.get("exec_note") and m["completed"]:
        lines.append(f"  exec: {m['exec_note']}")
    return lines
