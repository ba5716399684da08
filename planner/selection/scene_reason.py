"""Failure reasons of the scene-aware selection: one line that says which pose fails, why,
and what to change, from the counts of what removed the candidates.

A mixin of planner.selection.scene.SceneSelection (its state is set up there)."""

from __future__ import annotations

from collections import Counter

import numpy as np

from planner.selection.scene_base import GEOMETRIC_CONE_DEG, GRASP_FAULTS, USES
from twin.cell import ARMS

#: what an end's exact check lost a grasp to, for the reason line
_END_LOSS = {"ik": "have no IK solution", "collision": "collide at the grasp",
             "pre": "collide on the approach, the lift or closing"}  # fmt: skip


class Reasons:
    """Why a scene selection found no feasible tuple."""

    def _blockers(self, stage_prefix: str) -> list[str]:
        """What collided most in the exact checks of these stages (at most 3 names)."""
        cnt = Counter()
        for st, c in self.s.filter.blockers.items():
            if st.startswith(stage_prefix):
                cnt.update(c)
        names = Counter()
        for k, v in cnt.items():
            kind, _, geom = k.partition(": ")
            if kind == "robot-robot":
                names["the other arm"] += v
            elif kind == "robot-object":  # the gripper into the object it is to grasp
                names["the object itself"] += v
            elif not geom.startswith(("left/", "right/")):
                names[geom] += v
        return [n for n, _ in names.most_common(3)]

    def end_check(self, cfg, sc, st, want: int = 1) -> dict:
        """Each end checked densely when nothing was feasible: `sc.end_candidates` antipodal
        grasps on the object (centred, every grasp label and the pad tilt passed), at the
        pick (initial pose) and the place (target), for every arm, with the exact checks the
        selection uses (TupleFilter.pick_check / place_check: key pose, pre-pose, lift or
        release), the clearest first, until `want` pass per arm. Every strategy picks at the
        one and places at the other, so an end with none free is blocked for all of them.
        -> use -> {"grasps": n, "free": arms with a free grasp, "G": the free grasps (object
        frame), "lost": arm -> Counter, "blockers": [fixture names]}; an end the selection
        already has exact-feasible grasps of is not checked again ({"free": those arms})."""
        from planner.grasp.labels import antipodal_candidates

        f, out = self.s.filter, {}
        G = None
        for u in USES:
            have = [a for a in st.arms_for[u] if st.pools[(u, a)].G]
            if have:
                out[u] = {"grasps": 0, "free": have, "lost": {}, "blockers": [], "G": []}
                st.counts[f"end_{u}_free_arms"] = len(have)
                continue
            if G is None:
                rng = np.random.default_rng([int(cfg.seed), 3])
                G = antipodal_candidates(self.s.labeler.obj, sc.end_candidates, rng,
                                         cone_deg=GEOMETRIC_CONE_DEG)  # fmt: skip
                G, _ = self.centre(G)
                lab = self.s.labeler.label(G)
                tilt = np.degrees(np.arccos(np.clip(lab.cos_cone, -1.0, 1.0)))
                G = G[(lab.reason == 0) & (tilt <= cfg.max_pad_tilt_deg)]
            T = self.T_obj[u] @ G
            order = np.argsort(-self.sdf_clearance(T), kind="stable") if len(G) else []
            pre = "pk" if u == "pick" else "pl"
            stage = f"{pre}_collision"
            before = Counter(f.blockers.get(stage, Counter()))
            res = {"grasps": len(G), "free": [], "lost": {}, "blockers": [], "G": []}
            for arm in ARMS:
                other = next(a for a in ARMS if a != arm)
                sol = f.pick_ik(arm, T) if u == "pick" else f.place_ik(arm, T)
                lost = Counter()
                for i in order:
                    if not sol[pre].ok[i].any():
                        lost["ik"] += 1
                        continue
                    if u == "pick":
                        c = f.pick_check(arm, other, i, sol, T[i])
                    else:
                        c = f.place_check(arm, other, i, sol, T[i], direct=sc.direct_place)
                    if c.ok:
                        if arm not in res["free"]:
                            res["free"].append(arm)
                        res["G"].append(G[i])
                        if lost["free"] + 1 == want:
                            break
                        lost["free"] += 1
                        continue
                    lost[c.lost.removeprefix(f"{pre}_")] += 1
                lost.pop("free", None)
                res["lost"][arm] = lost
            hit = Counter(f.blockers.get(stage, Counter()))
            hit.subtract(before)
            names = Counter()
            for k, v in hit.items():
                kind, _, geom = k.partition(": ")
                if v > 0 and kind == "robot-scene":
                    names[geom] += v
            res["blockers"] = [n for n, _ in names.most_common(3)]
            out[u] = res
            st.counts[f"end_{u}_grasps"] = len(G)
            st.counts[f"end_{u}_free_arms"] = len(res["free"])
        return out

    def end_reason(self, ends: dict) -> str | None:
        """One line for the ends no grasp can take (end_check), None when both have one."""
        parts = []
        for u in USES:
            e = ends.get(u)
            if e is None or e["free"]:
                continue
            if e["grasps"] and all(set(c) <= {"ik"} for c in e["lost"].values()):
                continue  # none in reach of any arm: the reach reason says where and why
            if not e["grasps"]:
                parts.append(f"no {u} grasp: no grasp sampled on the object passes the labels")
                continue
            lost = "; ".join(
                f"{arm} arm: " + ", ".join(f"{v} {_END_LOSS.get(k, k)}"
                                           for k, v in e["lost"][arm].most_common() if v)
                for arm in ARMS if e["lost"].get(arm)
            )  # fmt: skip
            at = "at its initial pose" if u == "pick" else "at the target pose"
            line = (
                f"no {u} grasp is free for either arm: of {e['grasps']} grasps sampled "
                f"densely on the object (antipodal, every grasp label passed) {at}, {lost}"
            )
            if e["blockers"]:
                line += f" (most against {', '.join(e['blockers'])})"
            parts.append(line)
        if not parts:
            return None
        blocked = {u for u in USES if ends.get(u) is not None and not ends[u]["free"]}
        ways = (("pick", "starts with this pick"), ("place", "ends with this place"))
        must = " and ".join(w for u, w in ways if u in blocked)
        return (
            "; ".join(parts) + f"; every strategy (handover, one arm, placement) {must}, so "
            "none found a plan (a rarer grasp than these may exist): give it room there or "
            "change the pose"
        )

    def reason(self, sel, counts: Counter, arms_for: dict) -> str:
        """One line that says which pose fails, why, and what to change."""
        task = self.ctx.scene.task
        for u, what, T_obj, pre in (
            ("pick", "object", task.T_world_object_init, "pk"),
            ("place", "target", task.T_world_object_target, "pl"),
        ):
            arms = arms_for[u]
            n = counts[f"{u}_proposed"]
            ok = sum(counts[f"{u}_{a}_ok"] for a in arms)
            if ok:
                continue
            p = T_obj[:3, 3]
            grasp = counts[f"{u}_grasp"]
            sdf = sum(counts[f"{u}_{k}"] for k in ("sdf", "fingers", "gripper"))
            rest = n - sdf
            ik = min(counts[f"{u}_{a}_ik"] + counts[f"{u}_{a}_{pre}_ik"] for a in arms)
            why = self._reach_reason(u, what, p, pre, rest, ik, counts, arms)
            if why:
                return why
            exact = min(
                counts[f"{u}_{a}_{pre}_collision"] + counts[f"{u}_{a}_{pre}_pre"] for a in arms
            )
            if grasp and (grasp >= rest - ik or exact == 0):
                why = sorted(((counts[f"{u}_grasp_{k}"], v) for k, v in GRASP_FAULTS.items()
                              if counts[f"{u}_grasp_{k}"]), reverse=True)  # fmt: skip
                why = ", ".join(f"{c} {v}" for c, v in why[:4]) or "poor grasps"
                return (
                    f"no {u} grasp is good enough: of the {grasp} most clear of the scene "
                    f"(of {n} proposed), {why}; check the object's size and what is around "
                    f"the {what}"
                )
            hit = self._blockers(pre)
            blockers = ", ".join(hit) or "the table or fixtures"
            around = ", ".join(b for b in hit if b != "the object itself") if hit else blockers
            link = min(counts[f"{u}_{a}_link"] for a in arms)
            return (
                f"the {u} is blocked on every side by {blockers}: of {n} {u} grasps "
                f"proposed, {sdf} collide with the scene and {link} with the arm in the "
                f"screen, {ik} are out of reach, {grasp} are poor grasps, and all {exact} "
                f"checked exactly collide (gripper, arm or approach); "
                + (
                    f"move the {what} away from {around} or give the gripper room"
                    if around
                    else "check the object's size and shape against the gripper's"
                )
            )
        stages = {k: v for k, v in sel.lost.items() if v}
        worst = max(stages, key=stages.get) if stages else "none"
        n_hit = max(counts["pairs_overlap"], counts["pairs_grippers_hit"])
        crowded = counts["pairs"] and n_hit >= 0.9 * counts["pairs"]
        if worst in ("rg_collision", "none") and crowded:
            return (
                f"the grippers overlap on the object in {n_hit} of "
                f"{counts['pairs']} pick/place pairs and collide at the regrasp in "
                f"{sel.lost['rg_collision']} of {sel.n} tuples: it is too small for two "
                "grippers at once (a larger object, or a target pose that leaves room for "
                "other grasps)"
            )
        hint = {
            "ho_screen": "no handover pose is reachable for both arms: widen the cell's "
            "handover region or move it between the arms",
            "ho_collision": "the holding arm collides at the handover "
            f"({', '.join(self._blockers('ho')) or 'the scene'}): move the handover region",
            "rg_collision": "the grippers (or arms) collide at the regrasp: the object is "
            "too small for two grippers, or the handover region too tight",
            "ho_ik": "the handover is out of reach of the holding arm: move the region",
            "rg_ik": "the regrasp is out of reach of the receiving arm: move the region",
            "ho_pre": "the holding arm cannot back off after the handover",
        }.get(worst, "")
        return (
            f"none among {sel.n} tuples: picks and places are feasible but "
            + ", ".join(f"{k} {v}" for k, v in stages.items())
            + f" (most at {worst}{': ' + hint if hint else ''})"
        )

    def _reach_reason(self, u, what, p, pre, rest, ik, counts, arms) -> str | None:
        """Every collision-free grasp of a use lost to IK: 'out of reach' when no arm reaches
        the grasp itself, else in reach but not the pre-pose; None otherwise."""
        if rest <= 0 or ik < rest:
            return None
        # at the grasp itself (the screen's and the exact check's), per arm
        at = {a: counts[f"{u}_{a}_ik_grasp"] + counts[f"{u}_{a}_{pre}_ik"] for a in arms}
        where = f"the {what} at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m"
        if min(at.values()) >= rest:
            who = "either arm" if len(arms) > 1 else f"the {arms[0]} arm"
            dist = min(float(np.linalg.norm(p - self.base_pos[a])) for a in arms)
            return (
                f"{where} is out of reach of {who}: {min(at.values())} of {rest} collision-free "
                f"{u} grasps have no IK solution at the grasp ({dist:.2f} m from the nearest "
                "arm base); move it closer to an arm"
            )
        per = ", ".join(f"{a} arm {rest - at[a]}" for a in arms)
        back = self.s.motion.pregrasp_offset
        return (
            f"{where} is in reach but not its approach: of {rest} collision-free {u} grasps, "
            f"{per} reach the grasp and none its pre-pose {back:.2f} m back along the approach "
            f"(below the table or past the arm's reach); grasps from above need room over the "
            f"{what}, or try --strategy direct / auto"
        )

    def direct_reason(self, counts: Counter) -> str:
        """One line for a one-arm selection that found nothing: what removed the candidates,
        per arm, the largest first."""
        n = counts["direct_candidates"]
        parts = [f"{counts['direct_grasp']} of {n} candidates fail the grasp labels",
                 f"{counts['direct_sdf']} collide with the scene"]  # fmt: skip
        for arm in ("left", "right"):
            pre = f"direct_{arm}_"
            lost = {k.removeprefix(pre): v for k, v in counts.items()
                    if k.startswith(pre) and k != f"{pre}ok" and v}  # fmt: skip
            if lost:
                worst = sorted(lost.items(), key=lambda kv: -kv[1])
                parts.append(f"{arm} arm: " + ", ".join(f"{k} {v}" for k, v in worst))
        return "; ".join(parts) + " (ik: no IK solution at the pick or the place for that arm)"
