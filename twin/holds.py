"""Where the object sits in each hand while the twin runs: the grips it was held in, and how
far it moved or turned in each one after the grip closed.

A gripper holds the object while both of its fingers touch it (their pads or the pads'
contact cells, any of the object's geoms). A hold begins at the first such observation and
ends after `RELEASE_OBS` consecutive observations without it (a contact that flickers for a
step does not split a hold). The object's pose in the grasp frame, T_grasp_object, is
taken as the hold's reference `SETTLE_OBS` observations after it begins (the pads have
squeezed it by then); the hold's drift is the largest distance and angle of the object's
pose in the grasp frame from that reference over the rest of the hold, and after the fingers
lost it while the gripper did not open (a drop: how far it went before the hold ended). A
grasp that holds keeps the object within a millimetre or two (the cup: 1.5 mm and 0.7 deg,
from its touch down at the place); one that slips shows it here, in the hand it slipped in
and when, not only as a final pose off the target.

`HoldWatch` observes a `twin.sim.Twin` through its observers (every `every` physics steps,
20 ms by default), so a rehearsal or a lockstep run learns which grasp let the object go.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.cell import ARMS
from twin.poses import pose_error

SETTLE_OBS = 5  #: observations after a hold begins when its reference pose is taken
RELEASE_OBS = 3  #: observations without both fingers touching that end a hold
#: a hold's drift counts as a slip from this far (either figure): well above what a grasp
#: that holds shows (sub-millimetre) and below what fails a place (20 mm, 15 deg)
SLIP_MM, SLIP_DEG = 5.0, 5.0
#: [m] a gripper this much wider than at a hold's reference is opening (a release)
OPENING_M = 0.002


@dataclass
class Hold:
    """One hold of the object by one gripper."""

    arm: str
    index: int  #: its order among this arm's holds (0: the arm's first grip)
    t_start: float  #: [s] twin time when both fingers first touched the object
    t_end: float | None = None  #: [s] when the hold ended (None: still held)
    #: (4, 4) the grasp in the object's frame at the reference (T_object_grasp)
    G_object: np.ndarray | None = None
    drift_mm: float = 0.0  #: the largest distance of the object from its reference in the hand
    drift_deg: float = 0.0  #: the largest angle
    t_drift: float | None = None  #: [s] when the drift first reached the slip thresholds
    #: (4, 4) T_grasp_object at the hold's last observation in which the object touched
    #: nothing but this arm's gripper (carried: before a handover's other hand or the place's
    #: support touched it), None when never so: where the grip left it in the hand
    T_carried: np.ndarray | None = None

    @property
    def slipped(self) -> bool:
        return self.drift_mm >= SLIP_MM or self.drift_deg >= SLIP_DEG

    def score(self) -> float:
        """The drift against the slip thresholds (>= 1: a slip)."""
        return max(self.drift_mm / SLIP_MM, self.drift_deg / SLIP_DEG)

    def as_dict(self) -> dict:
        def arr(T):
            return None if T is None else T.tolist()

        return {"arm": self.arm, "index": self.index, "t_start": self.t_start,
                "t_end": self.t_end, "drift_mm": self.drift_mm, "drift_deg": self.drift_deg,
                "t_drift": self.t_drift, "slipped": self.slipped,
                "G_object": arr(self.G_object), "T_carried": arr(self.T_carried)}  # fmt: skip


class HoldWatch:
    """Observes a twin's holds (see the module doc). Attach with twin.observers.append(w)
    (or `watch(twin)`); `holds` lists every hold seen, in the order they began."""

    def __init__(self, twin, every: int = 10):
        self.twin, self.every = twin, max(1, int(every))
        sc, m = twin.scene, twin.model
        self._obj_body = sc.object_body
        #: arm -> the two finger bodies (those of its pad geoms; the pads' grid cells too)
        self._fingers = {a: tuple(int(m.geom_bodyid[g]) for g in sc.arms[a].pad_geoms)
                         for a in ARMS}  # fmt: skip
        self._arm_bodies = {a: {int(b) for b in sc.arms[a].body_ids} for a in ARMS}
        self.reset()

    def reset(self) -> None:
        self.holds: list[Hold] = []
        self._open: dict[str, Hold] = {}
        self._obs: dict[str, int] = {a: 0 for a in ARMS}  # observations into the open hold
        self._miss: dict[str, int] = {a: 0 for a in ARMS}
        self._ref: dict[str, np.ndarray] = {}  #: arm -> the open hold's reference pose
        self._width: dict[str, float] = {}  #: arm -> its opening at the reference
        self._count = {a: 0 for a in ARMS}
        self._k = 0

    def __call__(self, twin) -> None:
        self._k += 1
        if self._k % self.every:
            return
        self.observe()

    def _touched(self) -> set[int]:
        """The bodies the object touches now."""
        d, m = self.twin.data, self.twin.model
        n = d.ncon
        if n == 0:
            return set()
        b = m.geom_bodyid[d.contact.geom[:n]]  # (n, 2)
        on_obj = b == self._obj_body
        other = np.where(on_obj[:, 0], b[:, 1], np.where(on_obj[:, 1], b[:, 0], -1))
        return set(other[on_obj.any(axis=1)].tolist())

    def observe(self) -> None:
        tw = self.twin
        t = float(tw.time)
        touched = self._touched()
        touching = {a: f1 in touched and f2 in touched for a, (f1, f2) in self._fingers.items()}
        T_wo = None
        for a in ARMS:
            h = self._open.get(a)
            if touching[a]:
                self._miss[a] = 0
                if h is None:
                    h = Hold(a, self._count[a], t)
                    self._count[a] += 1
                    self._open[a], self._obs[a] = h, 0
                    self.holds.append(h)
                self._obs[a] += 1
            elif h is None:
                continue
            else:
                self._miss[a] += 1
                if self._miss[a] >= RELEASE_OBS:
                    h.t_end = t
                    del self._open[a]
                    self._ref.pop(a, None)
                    continue
                # lost without opening (a drop): how far it went counts; opened (a
                # release): the object is let go, what it does then is not the hold's
                if a not in self._ref or tw.gripper_width(a) > self._width[a] + OPENING_M:
                    continue
            if T_wo is None:
                T_wo = tw.object_pose()
            T_go = np.linalg.inv(tw.grasp_pose(a)) @ T_wo
            if self._obs[a] == SETTLE_OBS and a not in self._ref:
                self._ref[a], self._width[a] = T_go, tw.gripper_width(a)
                h.G_object = np.linalg.inv(T_go)
            elif a in self._ref:
                if touching[a] and touched <= self._arm_bodies[a]:
                    h.T_carried = T_go
                m, deg = pose_error(T_go, self._ref[a])
                h.drift_mm, h.drift_deg = max(h.drift_mm, 1000.0 * m), max(h.drift_deg, deg)
                if h.t_drift is None and h.slipped:
                    h.t_drift = t

    def worst(self) -> Hold | None:
        """The hold that moved the object most in its hand (against the slip thresholds),
        None when no hold had a reference."""
        held = [h for h in self.holds if h.G_object is not None]
        return max(held, key=Hold.score) if held else None


def watch(twin, every: int = 10) -> HoldWatch:
    """A HoldWatch attached to twin (twin.observers)."""
    w = HoldWatch(twin, every)
    twin.observers.append(w)
    return w
