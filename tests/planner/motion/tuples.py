"""Feasible key-pose tuples found by plain random search over geometric grasps.

Test scaffolding for motion generation, independent of the learned selection: antipodal
grasps on the task object, filtered by analytic IK and exact collision checks.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from planner.grasp.labels import GraspLabeler, antipodal_candidates
from planner.grasp.objects import from_trimesh_parts
from planner.handoff import KeyPoses, held_width
from planner.handoff import offset_pose as _offset
from planner.kinematics import AnalyticIK
from planner.motion.collision import CellChecker, Held
from twin.pointcloud import perceive
from twin.scene import Scene

DATA = Path(__file__).parent / "data"


def fixed_tuple(task: str) -> KeyPoses:
    """The key poses of a task's fixed handover tuple, data/<task>_tuple.json."""
    d = json.loads((DATA / f"{task}_tuple.json").read_text())
    return KeyPoses(**{k: np.array(v) for k, v in d["key_poses"].items()})


def _feasible(scene, checker, arm, T, state, ctx) -> bool:
    ik = AnalyticIK(scene.cell.T_flange_grasp)
    T_b = np.linalg.inv(scene.cell.T_world_base(arm)) @ T
    res = ik.solve(T_b[None], state[arm][None])
    return bool(checker.free_branches(arm, res.q[0], res.ok[0], state, **ctx).any())


@functools.lru_cache(maxsize=8)
def _grasps_cached(task_path: str, n: int, seed: int):
    from twin.task import load_task

    task = load_task(task_path)
    obj = from_trimesh_parts("task", task.object_parts(), task.object_mass)
    G = antipodal_candidates(obj, n, np.random.default_rng(seed))
    lab = GraspLabeler(obj).label(G)
    return G[lab.ok & (lab.contact_area >= 0.3)]


def object_grasps(scene: Scene, n: int = 2000, seed: int = 0) -> np.ndarray:
    return _grasps_cached(str(scene.task.path), n, seed)


def search_plan(scene: Scene, seed: int = 0, attempts: int = 40):
    """(KeyPoses, MotionResult) of the first candidate tuple that motion planning accepts."""
    from planner.motion import MotionError, SequencePlanner

    sp = SequencePlanner(scene, perceive(scene, n_object=1024).P_object)
    errors = []
    for i in range(attempts):
        kp = search_tuple(scene, seed=seed * 1000 + i)
        try:
            return kp, sp.plan(kp)
        except MotionError as e:
            errors.append(str(e))
    raise AssertionError(f"no tuple could be planned: {errors[:5]}")


def search_tuple(scene: Scene, seed: int = 0, tries: int = 400) -> KeyPoses:
    rng = np.random.default_rng(seed)
    G = object_grasps(scene)
    ch = CellChecker(scene)
    H, R = scene.cell.holding_arm, scene.cell.receiving_arm
    home = {a: scene.cell.home(a) for a in (H, R)}
    T0, T1 = scene.task.T_world_object_init, scene.task.T_world_object_target
    P_obj = perceive(scene, n_object=1024).P_object

    def ok(arm, T, up):
        wp = min(0.14, held_width(np.linalg.inv(T) @ (T0 if arm == H else T1), P_obj) + 0.03)
        c = {"width": {H: 0.14, R: 0.14} | {arm: wp}}
        return _feasible(scene, ch, arm, T, home, c) and _feasible(scene, ch, arm, up(T), home, c)

    pk = [g for g in G if (T0 @ g)[2, 2] < -0.5 and ok(H, T0 @ g, lambda T: _offset(T, back=0.1))]

    def pre_place(T):
        return _offset(T, up=0.1) if T[2, 2] < -0.5 else _offset(T, back=0.1, up=0.004)

    pl = [g for g in G if (T1 @ g)[2, 2] < 0.2 and ok(R, T1 @ g, pre_place)]
    assert pk and pl, (len(pk), len(pl))
    d = scene.cell.handover_direction
    for _ in range(tries):
        g_pk, g_pl = pk[rng.integers(len(pk))], pl[rng.integers(len(pl))]
        # holding gripper's approach roughly toward the receiving arm, random roll
        z = d + 0.3 * rng.normal(size=3)
        z /= np.linalg.norm(z)
        x = np.cross(z, rng.normal(size=3))
        x /= np.linalg.norm(x)
        ho = np.eye(4)
        ho[:3, :3] = np.c_[x, np.cross(z, x), z]
        ho[:3, 3] = (
            scene.cell.handover_center + rng.uniform(-1, 1, 3) * scene.cell.handover_half_size
        )
        W_pk, W_pl = T0 @ g_pk, T1 @ g_pl
        rg = ho @ np.linalg.inv(W_pk) @ T0 @ np.linalg.inv(T1) @ W_pl
        held = Held(H, np.linalg.inv(W_pk) @ T0)
        wh = held_width(held.T_grasp_object, P_obj)
        if not _feasible(scene, ch, H, ho, home, {"width": {H: wh, R: 0.14}, "held": held}):
            continue
        ik = AnalyticIK(scene.cell.T_flange_grasp)
        res = ik.solve((np.linalg.inv(scene.cell.T_world_base(H)) @ ho)[None], home[H][None])
        q_ho = res.q[0, np.flatnonzero(res.ok[0])[0]]
        st = {H: q_ho, R: home[R]}
        ctx = {"width": {H: wh, R: 0.14}, "held": held}
        if _feasible(scene, ch, R, rg, st, ctx) and _feasible(
            scene, ch, R, _offset(rg, back=0.1), st, ctx
        ):
            return KeyPoses(W_pk, ho, rg, W_pl)
    raise AssertionError("no feasible tuple found")
