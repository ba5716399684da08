"""Placement tuples of the scene-aware selection (strategy `placement`): one arm sets the
object down in a stable intermediate pose on the table and an arm (the same or the other)
picks it up again with another grasp and places it. For what one grasp cannot do and two
grippers cannot share: a small part turned over, a reorientation no single grasp survives.

1. Intermediate poses: the object's stable resting poses (trimesh's compute_stable_poses on
   its convex hull, about its centre of mass: the body frame) on the table top, at free
   positions (the object's cloud `placement_gap` from every fixture) ordered by the
   straight-line way init -> there -> target, each turned about the vertical in 90 deg
   steps; `SceneConfig.placement_poses` at most.
2. Screen, batched over every (intermediate pose, grasp): the one-arm grasps of the task
   (labels passed, OneArm.direct_grasps) need sphere clearance at both ends of a stage and an
   IK solution of its arm there; a pose is kept when some arm can do stage 1 (init -> it) and
   some arm stage 2 (it -> target), ordered by the lower bounds of their joint travel.
3. Exact: for the best `placement_checked` poses, each stage is a one-arm problem checked
   like a direct tuple (OneArm.one_arm: pick, pre-pick, lift at its start; pre-place,
   place, release and retreat at its end); a placement tuple is a pair of feasible stages
   (`placement_keep` of each at most), a Candidate with `stages`.
4. Where no arm can take the object from any checked intermediate pose to the target alone
   (`SceneConfig.placement_second`), a handover from there: the scene mode's handover batch
   on the task with the object starting at the intermediate pose (Selector.derived), for
   the `placement_handover_poses` poses the first stage reaches best.

A mixin of planner.selection.scene.SceneSelection (its state is set up there).
"""

from __future__ import annotations

from collections import Counter
from functools import cached_property

import numpy as np

from planner.handoff import Roles
from planner.selection.scene_base import Candidate, tuple_travel
from planner.selection.scene_direct import _nearest_pair_l1
from twin.cell import ARMS

#: [m] grid step of the candidate positions on the table, and the least distance between
#: two positions kept
GRID_STEP, POSITION_GAP = 0.05, 0.12
#: [m] the object's cloud at an intermediate pose keeps this from every fixture point (room
#: for the fingers) and from the table's edge
PLACEMENT_GAP, EDGE_MARGIN = 0.05, 0.08
#: a resting pose is used when quasi-static dropping ends in it this often at least
#: (compute_stable_poses' probability), at most MAX_RESTING of them
MIN_REST_PROB, MAX_RESTING = 0.04, 6
YAWS = np.radians([0.0, 90.0, 180.0, 270.0])  #: turns about the vertical tried per pose
#: [m] an intermediate position this near an arm's base is left out (the arm's own column)
BASE_KEEPOUT = 0.3


def _rz(a: float) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(a), np.sin(a)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


class Placement:
    """Tuples that set the object down and pick it up again (strategy `placement`)."""

    @cached_property
    def resting_poses(self) -> list[tuple[np.ndarray, float]]:
        """[(T (4, 4) the object's body frame resting on z = 0, probability)], the likeliest
        first (the stability about the object's centre of mass, from the model)."""
        import trimesh

        scene = self.ctx.scene
        hull = scene.task.object_mesh().convex_hull
        com = np.asarray(scene.model.body_ipos[scene.object_body], float)  # body frame
        T, prob = trimesh.poses.compute_stable_poses(hull, center_mass=com)
        out = [(np.asarray(t, float), float(p)) for t, p in zip(T, prob, strict=True)
               if p >= MIN_REST_PROB]  # fmt: skip
        return out[:MAX_RESTING]

    def placement_positions(self, n: int) -> np.ndarray:
        """Free table positions (n, 2) [m], by the way init -> there -> target (xy), at
        least POSITION_GAP apart."""
        from scipy.spatial import cKDTree

        cell, per = self.ctx.scene.cell, self.ctx.perception
        lo = cell.table_center_xy - cell.table_size_xy / 2 + EDGE_MARGIN
        hi = cell.table_center_xy + cell.table_size_xy / 2 - EDGE_MARGIN
        xs, ys = (np.arange(lo[i], hi[i] + 1e-9, GRID_STEP) for i in range(2))
        P = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
        for a in ARMS:
            P = P[np.linalg.norm(P - cell.T_world_base(a)[:2, 3], axis=1) > BASE_KEEPOUT]
        # fixtures: the scene's points above the table top
        fix = per.P_scene[per.P_scene[:, 2] > 0.003]
        r = float(np.linalg.norm(per.P_object, axis=1).max())  # the object's radius
        if len(fix):
            d, _ = cKDTree(fix[:, :2]).query(P)
            P = P[d > r + PLACEMENT_GAP]
        p0, p1 = self.T_obj["pick"][:2, 3], self.T_obj["place"][:2, 3]
        way = np.linalg.norm(P - p0, axis=1) + np.linalg.norm(P - p1, axis=1)
        out: list[np.ndarray] = []
        for i in np.argsort(way, kind="stable"):
            if all(np.linalg.norm(P[i] - q) >= POSITION_GAP for q in out):
                out.append(P[i])
                if len(out) == n:
                    break
        return np.array(out).reshape(-1, 2)

    def intermediate_poses(self, sc) -> np.ndarray:
        """Candidate intermediate object poses (m, 4, 4), at most sc.placement_poses: per
        position (best way first), every resting pose at every turn."""
        rest = self.resting_poses
        per_position = max(1, len(rest) * len(YAWS))
        P = self.placement_positions(max(1, sc.placement_poses // per_position))
        out = []
        for xy in P:
            for T_rest, _ in rest:
                for a in YAWS:
                    T = _rz(a) @ T_rest
                    T[:2, 3] += xy
                    out.append(T)
        return np.array(out[: sc.placement_poses]).reshape(-1, 4, 4)

    def _stage_costs(self, G, T_a, T_b, clear_a, clear_b) -> dict:
        """arm -> (m, n) lower bound of the joint travel [rad] of one-arm stages from object
        poses T_a to T_b (each (4, 4) or (m, 4, 4)) with grasps G (n): inf where a pose is
        not clear (clear_*: (m, n) or (n,)) or out of the arm's reach."""
        f = self.s.filter
        m = max(len(T) if T.ndim == 3 else 1 for T in (T_a, T_b))
        n = len(G)
        Wa = np.broadcast_to(T_a.reshape(-1, 1, 4, 4) @ G, (m, n, 4, 4))
        Wb = np.broadcast_to(T_b.reshape(-1, 1, 4, 4) @ G, (m, n, 4, 4))
        ok = np.broadcast_to(clear_a, (m, n)) & np.broadcast_to(clear_b, (m, n))
        out = {}
        for arm in ARMS:
            cost = np.full((m, n), np.inf)
            i, j = np.nonzero(ok)
            if len(i):
                sa = f._ik(arm, np.ascontiguousarray(Wa[i, j]))
                sb = f._ik(arm, np.ascontiguousarray(Wb[i, j]))
                cost[i, j] = _nearest_pair_l1(sa, sb)
            out[arm] = cost
        return out

    def placement_tuples(self, cfg, sc, st, grasps=None) -> list[Candidate]:
        """The exact-feasible placement tuples, the least travel first (at most 10). grasps:
        the object-frame grasps to try (default: OneArm.direct_grasps)."""
        counts: Counter = st.counts
        G = self.direct_grasps(st, sc, cfg.seed, cfg.max_pad_tilt_deg) if grasps is None else grasps
        mids = self.intermediate_poses(sc)
        counts["placement_resting"] = len(self.resting_poses)
        counts["placement_poses"] = len(mids)
        counts["placement_grasps"] = len(G)
        if not len(G) or not len(mids):
            return []
        T0, T1 = self.T_obj["pick"], self.T_obj["place"]
        tol = -sc.screen_tol
        clear0 = self.sdf_clearance(T0 @ G) > tol
        clear1 = self.sdf_clearance(T1 @ G) > tol
        clear_m = (self.sdf_clearance((mids[:, None] @ G).reshape(-1, 4, 4)) > tol).reshape(
            len(mids), len(G)
        )
        c1 = self._stage_costs(G, T0, mids, clear0, clear_m)  # init -> mid
        c2 = self._stage_costs(G, mids, T1, clear_m, clear1)  # mid -> target
        best1 = np.min([c1[a].min(1) for a in ARMS], axis=0)
        best2 = np.min([c2[a].min(1) for a in ARMS], axis=0)
        counts["placement_stage1_reachable"] = int(np.isfinite(best1).sum())
        counts["placement_stage2_reachable"] = int(np.isfinite(best2).sum())
        score = best1 + best2
        order = [k for k in np.argsort(score, kind="stable") if np.isfinite(score[k])]
        counts["placement_screened"] = len(order)
        out: list[Candidate] = []
        firsts: dict[int, list] = {}  # intermediate pose -> its feasible first stages

        def first_stage(k: int) -> list:
            if k not in firsts:
                counts["placement_checked"] += 1
                firsts[k] = self._stage(G, T0, mids[k], c1, k, sc, counts, "placement1")
            return firsts[k]

        for second in sc.placement_second:
            if out:
                break
            if second == "direct":
                for k in order[: sc.placement_checked]:
                    s1 = first_stage(k)
                    s2 = s1 and self._stage(G, mids[k], T1, c2, k, sc, counts, "placement2")
                    if s2:
                        counts["placement_ok_poses"] += 1
                        out += [self._composite(a, b) for a in s1 for b in s2]
            else:  # a handover from the intermediate pose: for the poses stage 1 reaches best
                ranked = [k for k in np.argsort(best1, kind="stable") if np.isfinite(best1[k])]
                tried = 0
                for k in ranked[: sc.placement_checked]:
                    if tried == sc.placement_handover_poses:
                        break
                    s1 = first_stage(k)
                    if not s1:
                        continue
                    tried += 1
                    s2 = self._handover_stage(cfg, mids[k], T1, counts)
                    if s2:
                        counts["placement_ok_poses"] += 1
                        out += [self._composite(a, b) for a in s1 for b in s2[: sc.placement_keep]]
        out.sort(key=lambda c: sum(_travel(s) for s in c.stages))
        out = out[:10]
        self.score_one_arm([s for c in out for s in c.stages if s.strategy == "direct"], cfg.seed)
        for c in out:
            c.conf = (c.stages[0].conf[0], c.stages[1].conf[1])
        return out

    def _stage(self, G, Ta, Tb, cost, k, sc, counts, tag) -> list[Candidate]:
        """One-arm stages Ta -> Tb with the grasps the screen kept for intermediate pose k."""
        arms = [a for a in ARMS if np.isfinite(cost[a][k]).any()]
        idx = np.flatnonzero(np.min([cost[a][k] for a in ARMS], axis=0) < np.inf)
        return self.one_arm(G[idx], Ta, Tb, arms, sc, counts, tag, keep=sc.placement_keep,
                            objects=(Ta, Tb))  # fmt: skip

    def _handover_stage(self, cfg, T_mid, T_end, counts) -> list[Candidate]:
        """Handover tuples from T_mid to T_end (the scene mode's batch on the task with the
        object starting at T_mid), each with its object poses."""
        from dataclasses import replace

        sub = type(self)(self.s.derived(T_mid, T_end))  # a SceneSelection of the stage
        sc = replace(cfg.scene, strategy="handover", max_batches=1)
        sub.run(replace(cfg, scene=sc))
        counts["placement_handover_checked"] += len(sub.last_run.tuples)
        found = [t for t in sub.last_run.tuples if t.ok]
        for t in found:
            t.objects = (T_mid, T_end)
        counts["placement_handover_ok"] += len(found)
        found.sort(key=_travel)
        return found

    @staticmethod
    def _composite(a: Candidate, b: Candidate) -> Candidate:
        return Candidate(Roles(a.roles.holding, b.roles.receiving), a.pick, b.place, a.G_pk,
                         b.G_pl, a.pk, b.pl, (float("nan"), float("nan")), ok=True,
                         strategy="placement", stages=(a, b))  # fmt: skip

    def placement_reason(self, counts: Counter) -> str:
        """One line for a placement that found nothing: where the candidates ran out."""
        c = counts
        if not c["placement_resting"]:
            return "the object has no stable resting pose to set it down in"
        if not c["placement_poses"]:
            return "no free position on the table to set the object down"
        if not c["placement_grasps"]:
            return f"none of {c['direct_candidates']} grasp candidates passes the grasp labels"
        if not c["placement_screened"]:
            return (
                f"of {c['placement_poses']} intermediate poses ({c['placement_resting']} resting "
                f"poses), {c['placement_stage1_reachable']} can be reached from the start with one "
                f"grasp and {c['placement_stage2_reachable']} left for the target with another "
                "(sphere clearance and IK at both ends), none both"
            )
        parts = []
        for tag, what in (("placement1", "setting down"), ("placement2", "picking up again")):
            lost = {
                k.removeprefix(f"{tag}_"): v
                for k, v in c.items()
                if k.startswith(f"{tag}_") and not k.endswith(("_ok", "checked")) and v
            }
            if lost:
                worst = sorted(lost.items(), key=lambda kv: -kv[1])
                parts.append(f"{what}: " + ", ".join(f"{k} {v}" for k, v in worst[:4]))
        return (f"{c['placement_checked']} intermediate poses checked exactly, none with both "
                "stages feasible; " + "; ".join(parts))  # fmt: skip


_travel = tuple_travel
