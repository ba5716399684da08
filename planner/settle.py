"""A tuple planned again with the object where physics shows the grips leave it.

The selection plans each grasp as if the object stayed exactly where the gripper closes on
it. Closing pads do move it: a tapered cup tilts until both pads sit flat (7.5 deg on
random_0160), a bottle closed on at its shoulder turns (16 deg), a thin leg turns in the
receiving hand once the holding hand lets go (19 deg). The object then reaches the place
with the grasp's error times its lever (30 mm at the cup's rim), or the handover's regrasp
closes where the object no longer is. The physics rehearsal measures the pose the object is
carried at in each hand (twin.holds.Hold.T_carried: the last moment it touched nothing but
that gripper); `settled_tuple` turns a failed rehearsal's measurements into the same
tuple with the poses that follow from them:

- a one-arm tuple: the place key pose PL = T_target inv(T_carried of the pick), so the
  object as held lands on its target;
- a handover: RG on the object where the holding hand carries it (HO T_carried of the pick,
  then the planned regrasp grasp on it), and PL from the regrasp's carried pose when the
  rehearsal had one and the pick had not moved the object (else the planned one: the new
  RG closes elsewhere on the object, and the next rehearsal measures that grip);

each grip marked settled (ChosenTuple.settled: motion carries the object at the measured
pose from that grip on, and the plan's grip phases record it for the verification), the
changed key configurations left to motion (its IK, its collision checks, every 2 ms
sample verified as before). In the twin the rehearsal is deterministic, so the measured
pose is the one the run will see; on a cell it is the twin's prediction of it. A composite
(placement) tuple is not settled here.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from planner.handoff import ChosenTuple, KeyPoses
from twin.poses import pose_error

#: a carried pose this far from the planned one (either figure) is worth planning again for
SETTLE_MM, SETTLE_DEG = 2.0, 2.0
#: corrections in a row of one ranked tuple (each after a failed rehearsal of the last)
MAX_SETTLES = 2


def _diff(T: np.ndarray, T_ref: np.ndarray) -> tuple[float, float]:
    """([mm], [deg]) of a pose from a reference pose."""
    m, deg = pose_error(T, T_ref)
    return 1000.0 * m, deg


def carried_poses(holds) -> dict[str, np.ndarray]:
    """Grip stage -> T_grasp_object (4, 4) where the rehearsal's hold of that grip carried
    the object (the first hold of each stage with a carried pose)."""
    out = {}
    for h in holds:
        st, T = h.get("stage"), h.get("T_carried")
        if st and T is not None and st not in out:
            out[st] = np.asarray(T, float)
    return out


def settled_tuple(chosen: ChosenTuple, holds, T_target: np.ndarray) -> tuple | None:
    """(the tuple planned again where the rehearsal's holds carried the object, {stage:
    (mm, deg) from the pose it was planned at}) or None when nothing moved beyond SETTLE_MM /
    SETTLE_DEG, or the tuple is a composite, or the pick's carried pose is unknown."""
    if chosen.stages or chosen.G_pk is None:
        return None
    seen = carried_poses(holds)
    T_pk = seen.get("pick")
    if T_pk is None:
        return None
    planned = dict(chosen.settled)
    planned.setdefault("pick", np.linalg.inv(chosen.G_pk))
    direct = chosen.strategy == "direct"
    if not direct and chosen.G_pl is not None:
        planned.setdefault("regrasp", np.linalg.inv(chosen.G_pl))
    moved = {st: _diff(T, planned[st]) for st, T in seen.items() if st in planned}
    if not any(mm >= SETTLE_MM or deg >= SETTLE_DEG for mm, deg in moved.values()):
        return None
    key, q = chosen.key_poses, dict(chosen.q)
    settled = {"pick": T_pk}
    if direct:
        pl = T_target @ np.linalg.inv(T_pk)
        kp = KeyPoses(key.pk, key.ho, key.rg, pl)
        drop = ("pl", "preplace", "place")
    else:
        if chosen.G_pl is None or key.ho is None:
            return None
        rg = key.ho @ T_pk @ chosen.G_pl  # the planned regrasp on the object as carried
        # the regrasp's carried pose applies where the regrasp stays where it was: when the
        # pick moved the object, the new RG closes elsewhere on it (the next rehearsal
        # measures that one)
        T_rg = seen.get("regrasp")
        mm, deg = moved["pick"]
        if T_rg is not None and mm < SETTLE_MM and deg < SETTLE_DEG:
            settled["regrasp"] = T_rg
        pl = T_target @ np.linalg.inv(settled.get("regrasp", planned["regrasp"]))
        kp = KeyPoses(key.pk, key.ho, rg, pl)
        drop = ("prerg", "rg", "pl", "preplace", "place")
    for k in drop:
        q.pop(k, None)
    return replace(chosen, key_poses=kp, q=q, settled=settled), moved
