"""Check a finished plan at every 2 ms sample: collisions and limits (Succ %, docs/metrics.md).

The state along the timeline (who holds the object, gripper openings) is replayed from the
phases, with the object resting where it was released.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planner.motion.collision import CellChecker, Held
from planner.plan import Plan
from twin.cell import UR12E_Q_MAX, UR12E_Q_MIN, UR12E_VMAX
from twin.gripper import gripper_geometry
from twin.scene import Scene


@dataclass
class Verification:
    samples: int = 0
    collisions: list = field(default_factory=list)  #: (phase name, t [s], Contact)
    limit_violations: list = field(default_factory=list)  #: (phase, what, value)
    max_v_ratio: float = 0.0  #: max |qd| / UR12e velocity limit over all samples
    max_a_ratio: float = 0.0  #: max |qdd| / acceleration limit (finite differences)

    @property
    def collision_free(self) -> bool:
        return not self.collisions

    @property
    def ok(self) -> bool:
        return not self.collisions and not self.limit_violations


def verify_plan(
    plan: Plan,
    scene: Scene,
    accel_limits: np.ndarray | None = None,
    max_report: int = 20,
    stride: int = 1,
) -> Verification:
    """Replay the plan's states; a grip phase's `width` is the opening closed on the object."""
    ch = CellChecker(scene)
    amax = scene.cell.accel_limits if accel_limits is None else accel_limits
    open_w = gripper_geometry().stroke
    q = {a: np.asarray(v, float).copy() for a, v in plan.q_start.items()}
    width = {a: open_w for a in q}
    held: Held | None = None
    T_obj = scene.task.T_world_object_init.copy()
    out = Verification()
    for ph in plan.phases:
        if ph.kind == "grip":
            a = ph.arms[0]
            ch.set_state(q, width=width, held=held, T_world_object=T_obj)
            T_obj = ch.T_world_object.copy()
            if ph.T_grasp_object is not None:  # a settled grip: where physics leaves it
                held = Held(a, np.asarray(ph.T_grasp_object, float))
                T_obj = ch.grasp_pose(a) @ held.T_grasp_object
            else:
                held = Held(a, np.linalg.inv(ch.grasp_pose(a)) @ T_obj)
            width[a] = ph.width if ph.width is not None else 0.0
            continue
        if ph.kind == "release":
            a = ph.arms[0]
            ch.set_state(q, width=width, held=held, T_world_object=T_obj)
            T_obj = ch.T_world_object.copy()
            if held is not None and held.arm == a:
                held = None
            width[a] = ph.width if ph.width is not None else open_w
            continue
        for a in ph.arms:
            Q, QD = ph.q[a], ph.qd[a]
            if np.any(Q < UR12E_Q_MIN) or np.any(Q > UR12E_Q_MAX):
                out.limit_violations.append((ph.name, f"{a} joint range", float("nan")))
            vr = float(np.max(np.abs(QD) / UR12E_VMAX))
            acc = np.diff(QD, axis=0) / np.diff(ph.t)[:, None] if len(ph.t) > 1 else np.zeros(1)
            ar = float(np.max(np.abs(acc) / amax)) if len(ph.t) > 1 else 0.0
            out.max_v_ratio, out.max_a_ratio = max(out.max_v_ratio, vr), max(out.max_a_ratio, ar)
            if vr > 1.0 + 1e-9:
                out.limit_violations.append((ph.name, f"{a} velocity", vr))
            if ar > 1.10:
                out.limit_violations.append((ph.name, f"{a} acceleration", ar))
        for i in range(0, len(ph.t), stride):
            for a in ph.arms:
                q[a] = ph.q[a][i]
            ch.set_state(q, width=width, held=held, T_world_object=T_obj)
            out.samples += 1
            if ch.collides() and len(out.collisions) < max_report:
                out.collisions.extend((ph.name, float(ph.t[i]), c) for c in ch.contacts()[:1])
        for a in ph.arms:
            q[a] = ph.q[a][-1]
    return out
