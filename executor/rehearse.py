"""Physics rehearsal: a planned tuple executed in a headless copy of the twin before it is
chosen, so a plan that drops, slips or tips its object in physics is ranked down and the
next-ranked tuple planned instead (`planner.api.Planner.run(cfg, rehearse=Rehearser())`,
PlanConfig.rehearse: how many at most).

The copy is the twin the plan will run on (twin.sim.Twin of the plan's task file: the same
pad contacts, feet and servo model), driven by the one executor (`executor.run.execute` on
the in-process transport, lockstep: executor.replay), so every rule of the real run (the
gripper waits, "closed on nothing", the tracking limit, the final pose within 2 cm and
15 deg) decides the rehearsal as it decides the run. The whole plan is rehearsed, not only
its contact moments: the lockstep twin runs about 4x faster than real time on this machine
(a 12.6 s cup plan in 3.2 s), and a slip shows in the transfer after a grip as much as at the
grip itself. Deterministic: the same plan ends in the same state every time.

The rehearsal also watches the object in the hands (twin.holds.HoldWatch): each grip's hold,
and how far the object moved or turned in the hand after the grip closed. A failed
rehearsal whose object slipped names the grip it slipped in (`Rehearsal.slip`, and in its
reason), so the planner can pass over the other tuples that carry the object in the same
grasp (planner.api.Planner.run) instead of rehearsing the same slip again.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from executor.replay import replay_plan
from planner.plan import Plan, plan_task
from twin.holds import Hold, watch
from twin.sim import Twin

#: the hold entries that are poses (kept on the Rehearsal, left out of its plan record)
POSES = ("G_object", "T_carried")


@dataclass(frozen=True)
class Rehearsal:
    """What the rehearsal of one plan found."""

    ok: bool
    reason: str  #: why it failed (one line: the executor's note), "" when it did not
    wall_s: float  #: [s] the rehearsal's wall time
    final_pos_err_m: float
    final_angle_err_deg: float
    dropped: bool
    failure: str = ""  #: executor.metrics.FAILURE_CLASSES key, "" when it executes
    #: twin.holds.Hold.as_dict() of each grip's hold, in order, with its grip phase's name
    #: ("grip") and stage ("stage": "pick", "regrasp", ...; None for a hold no grip explains)
    holds: tuple = ()
    #: the hold the object slipped in most (a Hold.as_dict() with its grip's phase name as
    #: "grip"), None when it moved in no hand beyond twin.holds.SLIP_MM / SLIP_DEG
    slip: dict | None = None

    def as_dict(self) -> dict:
        return {"ok": self.ok, "reason": self.reason, "wall_s": self.wall_s,
                "final_pos_err_mm": 1000.0 * self.final_pos_err_m,
                "final_angle_err_deg": self.final_angle_err_deg,
                "dropped": self.dropped, "failure": self.failure,
                "slip": None if self.slip is None else
                {k: v for k, v in self.slip.items() if k not in POSES}}  # fmt: skip


def grip_phases(plan: Plan) -> dict[tuple[str, int], object]:
    """(arm, k) -> that arm's k-th grip phase in the plan (the k-th hold a
    twin.holds.HoldWatch sees of that arm)."""
    out, count = {}, {}
    for ph in plan.phases:
        if ph.kind == "grip":
            for a in ph.arms:
                k = count.get(a, 0)
                out[(a, k)] = ph
                count[a] = k + 1
    return out


def slip_phrase(h: dict) -> str:
    """One clause on where the object slipped: "it turned 18 deg and moved 2 mm in
    'right grip (regrasp)'"."""
    what = (f"turned {h['drift_deg']:.0f} deg and moved {h['drift_mm']:.0f} mm"
            if h["drift_deg"] >= 1 else f"moved {h['drift_mm']:.0f} mm")  # fmt: skip
    return f"it {what} in the hand of '{h['grip']}'"


class Rehearser:
    """Rehearses plans; one twin per task file, reset before each plan."""

    def __init__(self, twin: Twin | None = None):
        """twin: the copy to rehearse on (default: built from each plan's task, cached)."""
        self._twins: dict[str, Twin] = {}
        self._given = twin
        self._watches: dict = {}

    def twin_for(self, plan: Plan) -> Twin:
        """The given twin, else the plan's task; a plan made from the cameras is rehearsed
        with the object where the cameras saw it (the estimate it carries), never at the
        task file's pose, which a real cell does not know."""
        if self._given is not None:
            return self._given
        task = plan_task(plan)
        key = str(task.path)
        if (plan.settings or {}).get("perception") == "cameras":
            T = np.asarray(plan.scores["perception"]["T_world_object_estimate"], float)
            task = replace(task, T_world_object_init=T)
            key += ":" + T.round(9).tobytes().hex()
        if key not in self._twins:
            self._twins[key] = Twin(task)
        return self._twins[key]

    def _watch(self, tw: Twin):
        w = self._watches.get(id(tw))
        if w is None or w.twin is not tw:
            w = self._watches[id(tw)] = watch(tw)
        w.reset()
        return w

    def __call__(self, plan: Plan) -> Rehearsal:
        t0 = time.perf_counter()
        tw = self.twin_for(plan)
        w = self._watch(tw)
        rep = replay_plan(plan, tw)
        grips = grip_phases(plan)

        def named(h: Hold) -> dict:
            ph = grips.get((h.arm, h.index))
            return h.as_dict() | {"grip": f"{h.arm} grip" if ph is None else ph.name,
                                  "stage": None if ph is None else ph.stage}  # fmt: skip

        worst = w.worst()
        slip = named(worst) if worst is not None and worst.slipped else None
        reason = "" if rep.exec_success else rep.note
        if reason and slip is not None:
            reason += f"; {slip_phrase(slip)}"
        return Rehearsal(
            ok=bool(rep.exec_success),
            reason=reason,
            wall_s=time.perf_counter() - t0,
            final_pos_err_m=float(rep.final_pos_err_m),
            final_angle_err_deg=float(rep.final_angle_err_deg),
            dropped=bool(rep.dropped),
            failure=rep.failure,
            holds=tuple(named(h) for h in w.holds),
            slip=slip,
        )
