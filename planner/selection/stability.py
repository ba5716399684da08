"""Grip stability without simulation: how far a held grasp is from slipping.

Two margins per grasp, each the pads' friction capacity over the load it must carry (1: at
the edge of slipping; the load is the object's weight plus an inertial load at the planned
tool acceleration, from any direction, so both are worst cases over the transport):

- `friction`: the pads' sliding friction against the object's weight (2 mu F / m (g + a)).
  The same for every grasp of one object at one force: a check, not a ranking term.
- `torque`: the turn about the closing axis (a bottle held at its neck far from its centre of
  mass turns between the pads). Capacity: per pad, the torsional friction (MuJoCo's condim 4
  coefficient, a length) and the sliding friction over the contact patch's lever (the mean
  distance of the pad's touching lines from their centroid: a sliver of contact has none);
  load: m (g + a) times the centre of mass's distance from the closing axis through the
  patches. It differs from grasp to grasp and ranks them (SceneConfig.w_stability).

The pad contact area (the labels' CA, GraspLabels.contact_area) enters through the lever;
it is reported beside the margins. The figures are the twin's: the gripper model's force,
friction and torsional friction (mjcf/gripper/gripper.xml), the object's mass and centre of
mass from the task's model. The gripper model (`GripModel`) is planner.grip's, which motion's
held-object limit (planner.motion.held) shares: the same capacities, there against the load
at each sample of a timed segment instead of a worst case.
"""

from __future__ import annotations

import numpy as np

from planner.grip import GRAVITY, GripModel  # noqa: F401  (GripModel re-exported)


def grasp_margins(labeler, G: np.ndarray, com: np.ndarray, mass: float,
                  grip: GripModel) -> dict[str, np.ndarray]:  # fmt: skip
    """Per grasp G (N, 4, 4, the labels' object-frame grasps): `torque` and `friction`
    margins, the `lever` [m], the centre of mass's `arm` [m] from the closing axis and the
    pad `contact_area` fraction, each (N,)."""
    G = np.asarray(G, float).reshape(-1, 4, 4)
    res = [labeler._lines(G[i : i + 48]) for i in range(0, len(G), 48)]
    centre = np.concatenate([r["patch_centre"] for r in res])
    lever = np.concatenate([r["patch_lever"] for r in res])
    ca = np.concatenate([r["contact_area"] for r in res])
    R, t = G[:, :3, :3], G[:, :3, 3]
    x = R[:, :, 0]  # closing axis, object frame
    c = np.einsum("gij,gj->gi", R, centre) + t  # where the patches hold it, object frame
    v = np.asarray(com, float)[None] - c
    arm = np.linalg.norm(v - np.einsum("gi,gi->g", v, x)[:, None] * x, axis=1)
    load = mass * (GRAVITY + grip.accel)  # [N]
    cap = grip.torsion_capacity(lever)  # [N m]
    torque = cap / np.maximum(load * arm, 1e-9)
    friction = np.full(len(G), grip.sliding_capacity / load)
    return {"torque": torque, "friction": friction, "lever": lever, "arm": arm,
            "contact_area": ca}  # fmt: skip


def held_grasps(t) -> list[np.ndarray]:
    """The object-frame grasps a tuple (planner.selection.scene_base.Candidate) carries the
    object in: the pick's (to the handover or the place), a handover's place grasp, each
    stage's of a composite."""
    if t.stages:
        return [g for s in t.stages for g in held_grasps(s)]
    if t.strategy == "direct":
        return [t.G_pk]
    return [t.G_pk, t.G_pl]


def tuple_margins(labeler, tuples, com, mass, grip: GripModel) -> dict[str, np.ndarray]:
    """Per tuple: the smallest `torque` and `friction` margin and `contact_area` over the
    grasps it carries the object in."""
    Gs = [held_grasps(t) for t in tuples]
    flat = np.array([g for gs in Gs for g in gs]).reshape(-1, 4, 4)
    if not len(flat):
        return {k: np.zeros(0) for k in ("torque", "friction", "contact_area")}
    m = grasp_margins(labeler, flat, com, mass, grip)
    out = {k: np.empty(len(tuples)) for k in ("torque", "friction", "contact_area")}
    i = 0
    for j, gs in enumerate(Gs):
        for k in out:
            out[k][j] = m[k][i : i + len(gs)].min()
        i += len(gs)
    return out


def stability_penalty(margin: np.ndarray, target: float) -> np.ndarray:
    """0 at a margin of `target` or more, rising linearly to 1 at 0."""
    return np.clip(1.0 - np.asarray(margin, float) / target, 0.0, 1.0)
