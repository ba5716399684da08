"""The gripper's half turn: the same grip with the last joint turned by pi.

A parallel-jaw gripper whose collision geometry maps onto itself under a rotation of pi about
its approach axis (the grasp frame's +z; docs/frames.md 3) holds an object the same way after
that rotation: the pads trade places, the volume the gripper fills, the contacts and the held
width are the same. With the gripper mounted coaxially on the flange, the rotation is exactly
q6 -> q6 + pi of the arm's configuration (joints 1-5 unchanged), so every exact check the
selection made at a key pose (the arm's links, the gripper, the held object, the other arm)
holds unchanged for the turned grasp.

What changes is the travel to and from the key poses: the analytic IK returns q6 nearest
home's, which can be nearly a half turn from the one the arm could use. On the cup (seed 0,
one arm) the pick's q6 is 2.96 rad from home's 0: the wrist's turn, 1.0 s at its speed limit,
sets the time of the move from home. Turned, the pick's q6 is -0.18 rad.

A tuple has two grasps: the holding arm's (pick and handover) and the receiving arm's
(regrasp and place); a one-arm tuple one (pick and place: the same grasp, turned together).
`fastest_turns` tries each grasp as it is and turned and keeps the combination with the
shortest estimated cycle (planner.selection.cycle.cycle_estimate; the method's Traj delta,
PK -> HO + RG -> PL, is the same for all: both ends of each grasp's span turn together).
A composite's stages are turned each on its own (each is its own grip).
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache
from itertools import product

import numpy as np

from planner.handoff import CONFIG_POSES, HOLDING, ChosenTuple, KeyPoses
from planner.motion.keyconfig import nearest_turn
from planner.selection.cycle import cycle_estimate
from twin.gripper import GripperGeometry, gripper_geometry

#: T_grasp_grasp' of the half turn about the approach axis
HALF_TURN = np.diag([-1.0, -1.0, 1.0, 1.0])

#: the configurations of each grasp in the order the arm visits them
HOLDING_POSES = ("prepick", "pk", "ho")
RECEIVING_POSES = ("prerg", "rg", "pl", "preplace", "place")


def gripper_half_turn_symmetric(geom: GripperGeometry | None = None, tol: float = 1e-6) -> bool:
    """Whether every collision box of the gripper has a twin of the same size at its centre
    turned by pi about the approach axis, on the other finger for a finger's box (at any
    opening: the fingers move by +-width/2 along x, which the turn swaps)."""
    geom = geom or gripper_geometry()
    boxes = [(np.asarray(c, float), np.asarray(h, float), s) for _, c, h, s in geom.boxes]
    for c, h, side in boxes:
        c_turned = np.array([-c[0], -c[1], c[2]])
        twin = [s == -side and np.allclose(c2, c_turned, atol=tol) and np.allclose(h2, h, atol=tol)
                for c2, h2, s in boxes]  # fmt: skip
        if not any(twin):
            return False
    return True


@lru_cache(maxsize=1)
def _default_gripper_symmetric() -> bool:
    return gripper_half_turn_symmetric()


def mount_commutes(T_flange_grasp: np.ndarray, tol: float = 1e-9) -> bool:
    """Whether a half turn of the flange (q6 + pi) is a half turn of the grasp frame about its
    approach axis: the mount is a turn about z and an offset along it."""
    T = np.asarray(T_flange_grasp, float)
    return bool(np.allclose(HALF_TURN @ T @ HALF_TURN, T, atol=tol))


def applies(cell) -> bool:
    """The half turn is exact for this cell's gripper and mount."""
    return mount_commutes(cell.T_flange_grasp) and _default_gripper_symmetric()


def _chain(t: ChosenTuple, poses: tuple[str, ...], q_home: np.ndarray, turned: bool) -> dict:
    """The configurations of `poses` that t carries, the last joint half turned where
    `turned`, each at the turn of its joints nearest the previous one (from home) in range."""
    dq = np.array([0.0, 0.0, 0.0, 0.0, 0.0, np.pi if turned else 0.0])
    out, prev = {}, np.asarray(q_home, float)
    for p in poses:
        if p in t.q:
            out[p] = prev = nearest_turn(np.asarray(t.q[p], float) + dq, prev)
    return out


def half_turned(t: ChosenTuple, cell, holding: bool, receiving: bool) -> ChosenTuple:
    """t with the holding arm's grasp (pick, handover) and / or the receiving arm's (regrasp,
    place) half turned: key poses, object-frame grasps and configurations. A one-arm tuple's
    two ends are one grasp: both flags must agree."""
    if t.stages:
        raise ValueError("half_turned: a composite's stages are turned one by one")
    if t.strategy == "direct" and holding != receiving:
        raise ValueError("half_turned: a one-arm tuple's pick and place are one grasp")
    H, R = t.roles
    k = t.key_poses

    def turned(T, flag):
        return None if T is None else (np.asarray(T, float) @ HALF_TURN if flag else T)

    q = dict(t.q)
    if t.strategy == "direct":
        q |= _chain(t, HOLDING_POSES + RECEIVING_POSES, cell.home(H), holding)
    else:
        q |= _chain(t, HOLDING_POSES, cell.home(H), holding)
        q |= _chain(t, RECEIVING_POSES, cell.home(R), receiving)
    return replace(
        t,
        key_poses=KeyPoses(
            turned(k.pk, holding),
            turned(k.ho, holding),
            turned(k.rg, receiving),
            turned(k.pl, receiving),
        ),  # fmt: skip
        G_pk=turned(t.G_pk, holding),
        G_pl=turned(t.G_pl, receiving),
        q=q,
    )


def fastest_turns(cell, t: ChosenTuple) -> tuple[ChosenTuple, dict]:
    """t with each grasp as it is or half turned, whichever combination has the shortest
    estimated cycle (ties: as it is). Returns (the tuple, a record: the estimates [s] before
    and after, the grasps turned)."""
    if t.stages:
        parts = [fastest_turns(cell, s) for s in t.stages]
        stages = tuple(p[0] for p in parts)
        first, last = stages[0], stages[-1]
        out = replace(t, stages=stages,
                      key_poses=KeyPoses(first.key_poses.pk, t.key_poses.ho, t.key_poses.rg,
                                         last.key_poses.pl),
                      G_pk=first.G_pk, G_pl=last.G_pl)  # fmt: skip
        return out, {
            "before_s": sum(p[1]["before_s"] for p in parts),
            "after_s": sum(p[1]["after_s"] for p in parts),
            "turned": [f"{k}:{x}" for k, p in enumerate(parts) for x in p[1]["turned"]],
        }
    options = (
        [(False, False), (True, True)]
        if t.strategy == "direct"
        else list(product((False, True), repeat=2))
    )
    plain = half_turned(t, cell, False, False)  # the same tuple, turns nearest home
    before = cycle_estimate(cell, plain)
    best, best_s, best_flags = t, before, (False, False)
    for flags in options[1:]:
        cand = half_turned(t, cell, *flags)
        s = cycle_estimate(cell, cand)
        if s < best_s - 1e-3:
            best, best_s, best_flags = cand, s, flags
    names = ("one arm",) if t.strategy == "direct" else ("holding", "receiving")
    turned = [n for n, flag in zip(names, best_flags, strict=False) if flag]
    return best, {"before_s": before, "after_s": best_s, "turned": turned}


assert set(HOLDING_POSES) | set(RECEIVING_POSES) == set(CONFIG_POSES)
assert all(CONFIG_POSES[p] == HOLDING for p in HOLDING_POSES)
