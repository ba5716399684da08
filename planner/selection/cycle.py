"""The estimated cycle time of a tuple, home to home: what the scene mode compares strategies
and the gripper's half turns by (planner.selection.scene, planner.selection.half_turn)."""

from __future__ import annotations

import numpy as np

#: [s] an estimate of one gripper action (close on the object or open to release) for the
#: cycle-time comparison of strategies; the plan times the real ones
GRIPPER_ACTION_S = 0.6


def _move_s(a, b, v, acc) -> float:
    """[s] rest-to-rest time of the straight joint move a -> b at speeds v and accelerations
    acc (trapezoidal per joint, the slowest joint)."""
    d = np.abs(np.asarray(b, float) - np.asarray(a, float))
    ramp = v * v / acc  # the distance of a full accelerate + decelerate
    t = np.where(d > ramp, d / v + v / acc, 2.0 * np.sqrt(d / acc))
    return float(t.max())


def cycle_estimate(cell, t) -> float:
    """[s] home to home, from the tuple's configurations: straight rest-to-rest moves at the
    cell's speeds and accelerations (moves of both arms that the sequence runs together count
    their slower), approaches and retreats as moves, GRIPPER_ACTION_S per gripper action.
    A comparison of strategies, not a plan's duration. A composite: the sum of its stages
    (each from home to home). t: a scene_base.Candidate or a handoff.ChosenTuple (roles,
    strategy, stages and the configurations `q`)."""
    from twin.cell import UR12E_VMAX

    if t.stages:
        return sum(cycle_estimate(cell, s) for s in t.stages)
    v = UR12E_VMAX * (1.0 - cell.velocity_margin) * cell.speed_scale
    acc = np.asarray(cell.accel_limits, float)
    q = t.q
    H, R = t.roles

    def m(a, b):
        return _move_s(a, b, v, acc)

    place = q.get("place", q["pl"])
    before_place = q.get("preplace", place)
    total = m(cell.home(H), q.get("prepick", q["pk"])) + m(q.get("prepick", q["pk"]), q["pk"])
    if t.strategy == "direct":
        total += m(q["pk"], before_place) + m(before_place, place) + m(place, cell.home(R))
        return total + 2 * GRIPPER_ACTION_S
    total += max(m(q["pk"], q["ho"]), m(cell.home(R), q["prerg"])) + m(q["prerg"], q["rg"])
    total += max(m(q["ho"], cell.home(H)), m(q["rg"], before_place)) + m(before_place, place)
    return total + m(place, cell.home(R)) + 4 * GRIPPER_ACTION_S
