"""Scene-aware selection (mode `scene`): tuples built from grasps that already fit the scene.

Algorithm 1 of the method pairs N independent 4-pose tuples and lets the scene act only in
the last k steps; on a table, a bin or a shelf most of its pick grasps collide and N tuples
multiply the per-pose failure rates (issue 14). This mode instead:

1. proposes grasps in one batched prior call (`SceneConfig.proposals` rows steered as pick
   candidates at T_init, as many as place candidates at T_target), guided at the
   denoiser's clean-sample prediction by a cheap screen energy (gripper + wrist spheres
   against the scene SDF, at the grasp and its pre-pose) and resampled in proportion to
   exp(-E / tau) between steps (planner.selection.resample, SMC / Feynman-Kac steering);
2. screens them batched before any pairing: sphere clearance to the SDF, analytic IK
   existence at the grasp and its pre-pose per arm, a coarse arm-link check (spheres on
   the IK branches' elbow and wrist frames against the SDF), the grasp labels' fatal
   reasons (pads miss, too wide, penetration) and pad tilt, the discriminator's floor;
3. checks the best `keep` survivors per use and arm exactly, one grasp at a time
   (TupleFilter.pick_check / place_check: the key pose and every pre-pose of the motion);
4. pairs exact-feasible picks and places for both arm roles (holding, receiving): left
   picks and right places, and the reverse (`SceneConfig.roles`), keeps pairs whose
   grippers clear each other on the object, builds handover candidates for each pair (the
   object turned so the holding gripper approaches along d and the receiving one against
   it, at angles about d, in the handover region), screens them (IK, SDF) and checks the
   best one exactly (TupleFilter.tuple_check);
5. repeats with a further batch until `cf_target` tuples are feasible or the time budget
   ends (adaptive budget); ranks the survivors by confidence, the joint travel of the
   configurations motion will plan from, and the role preference.

Its output is a Selection like the method's (ranked ChosenTuples: key poses, roles, the
filter's configurations), so the planning API and motion treat both alike. The steps live in
scene_grasps (1), scene_screen (2, 3), scene_pairing (4) and scene_reason (why none).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from planner.grasp.labels import REASONS
from planner.handoff import Roles
from planner.selection import half_turn
from planner.selection.cycle import GRIPPER_ACTION_S, cycle_estimate  # noqa: F401  (re-exported)
from planner.selection.energies import KeyPoseBatch, all_terms
from planner.selection.filter import STAGES
from planner.selection.geomsdf import PrimitiveSDF, finger_points
from planner.selection.result import Selection, _norm
from planner.selection.sampler import SamplerConfig, SceneConfig
from planner.selection.scene_base import (  # noqa: F401  (the mode's constants, re-exported)
    FINGER_MARGIN,
    FINGER_SPACING,
    FINGER_TOL,
    GRIPPER_GAP,
    GRIPPER_SPACING,
    LINK_RADIUS,
    SCREEN_MARGIN,
    USES,
    Candidate,
    GraspPool,
    _np64,
    tuple_travel,
)
from planner.selection.scene_direct import OneArm
from planner.selection.scene_grasps import GraspProposals
from planner.selection.scene_pairing import Pairing
from planner.selection.scene_placement import Placement
from planner.selection.scene_reason import Reasons
from planner.selection.scene_screen import GraspScreen
from planner.selection.sdf import build_screen_sdf
from planner.selection.stability import GripModel, stability_penalty, tuple_margins


@dataclass
class _Run:
    """The state of one scene selection across its batches."""

    roles: list  #: the role assignments tried (Roles)
    rng: np.random.Generator
    pools: dict = field(default_factory=dict)  #: (use, arm) -> GraspPool
    used: set = field(default_factory=set)  #: pairs already tried
    tuples: list = field(default_factory=list)  #: every Candidate checked exactly
    lost: dict = field(default_factory=lambda: {k: 0 for k in STAGES} | {"ho_screen": 0})
    counts: Counter = field(default_factory=Counter)
    timing: Counter = field(default_factory=Counter)
    smc: Counter = field(default_factory=Counter)
    batches: int = 0

    def __post_init__(self):
        self.arms_for = {"pick": sorted({r.holding for r in self.roles}),
                         "place": sorted({r.receiving for r in self.roles})}  # fmt: skip
        self.pools = {(u, a): GraspPool() for u in USES for a in self.arms_for[u]}

    @property
    def cf(self) -> int:
        return int(sum(t.ok for t in self.tuples))


class SceneSelection(GraspProposals, GraspScreen, Pairing, Reasons, OneArm, Placement):
    """The `scene` mode on the models and context of a Selector."""

    def __init__(self, selector, clock=time.perf_counter, budget_clock=None):
        """clock: wall time, for the timings and the max_time_s cap; budget_clock: what
        time_budget_s is counted in (default: this process's CPU time, so that a busy
        machine does not cut the batches short: the same seed, the same selection; a test
        passes the same fake clock to both)."""
        self.s = selector
        self.ctx = selector.ctx
        self._grip = None  #: (centre of mass, mass, GripModel), read on first use
        self.clock = clock
        self.budget_clock = budget_clock or (clock if clock is not time.perf_counter
                                             else time.process_time)  # fmt: skip
        cell = self.ctx.scene.cell
        self.cell_roles = Roles(cell.holding_arm, cell.receiving_arm)
        self.base_pos = {a: cell.T_world_base(a)[:3, 3] for a in self.cell_roles}
        self.T_base_world = {a: np.linalg.inv(cell.T_world_base(a)) for a in self.cell_roles}
        # the screen's distance grid: the table plane signed, fixtures (thin walls, plates,
        # posts) unsigned; the context's SDF (the method's energies) signs whole regions
        # beside thin fixtures negative
        per = self.ctx.perception
        lo = np.r_[cell.table_center_xy - cell.table_size_xy / 2 - 0.2, -0.15]
        hi = np.r_[cell.table_center_xy + cell.table_size_xy / 2 + 0.2, 1.2]
        P = per.P_object[np.random.default_rng(0).permutation(len(per.P_object))[:512]]
        self.P_obj = torch.as_tensor(P, dtype=torch.float32)
        self.clearance: dict[str, np.ndarray] = {}  #: use -> screen clearance per proposal
        # the grasp labels' pad test on 3 x 3 lines per pad (not 5 x 9), for centring the
        # proposals between the pads (0.02 s per 384 grasps)
        from planner.grasp.labels import REASONS, GraspLabeler, LabelConfig

        self.centre_labeler = GraspLabeler(selector.labeler.obj, LabelConfig(n_y=3, n_z=3))
        self._no_contact = [REASONS.index(r) for r in ("miss", "too_wide")]
        # the method's fatal label reasons, and a pad contact under the labels' min_ca (10 %
        # of a pad face): centred and raised proposals can end on a sliver of the object,
        # which the twin's physics drops (t_brick: a 2 % pick contact lost the brick); and a
        # pad that has to sweep through material to reach its contact (`sweep`): it meets
        # that material first and shoves the object (t_brick seed 0: a pad closing on the
        # stem met the bar's corner with 75 N, the brick turned in the hand and the closed
        # fingers were then where the receiving gripper came in at the handover)
        self.fatal = [*selector.fatal, REASONS.index("contact_area"), REASONS.index("sweep")]
        self.sdf = build_screen_sdf(per.P_scene, lo, hi, voxel=0.02)
        # exact distances to the primitive fixtures for the closed fingers (mm matter there)
        task = self.ctx.scene.task
        #: use -> the object's pose there (the task's, float64; the context holds float32)
        self.T_obj = dict(zip(USES, (task.T_world_object_init, task.T_world_object_target)))
        self.prim = {u: PrimitiveSDF(self.ctx.scene, near=T[:3, 3]) for u, T in self.T_obj.items()}
        # surface points of the fingers: fine for the screen, coarse for steering proposals
        self.fingers = {}
        for name, sp in (("fine", FINGER_SPACING), ("coarse", 1.5 * FINGER_SPACING)):
            fp, side = finger_points(sp)
            self.fingers[name] = (torch.as_tensor(fp, dtype=torch.float32),
                                  torch.as_tensor(side, dtype=torch.float32))  # fmt: skip
        self.gripper_pts = {}
        for name, sp in (("fine", GRIPPER_SPACING), ("coarse", 1.5 * GRIPPER_SPACING)):
            gp, gside = finger_points(sp, palm=True)
            self.gripper_pts[name] = (torch.as_tensor(gp, dtype=torch.float32),
                                      torch.as_tensor(gside, dtype=torch.float32))  # fmt: skip
        # the closed fingers are checked where they close: at the pick, and at the place
        # pose `place_clearance` above the target, where motion releases
        self.T_close = {"pick": self.ctx.T_init.clone(), "place": self.ctx.T_target.clone()}
        self.T_close["place"][2, 3] += self.s.motion.place_clearance

    # --- 5. the whole mode ---------------------------------------------------------------
    def run(self, cfg: SamplerConfig, log=None) -> Selection:
        # at most `proposals` per use, and 2 N when N tuples are asked for fewer
        sc = replace(cfg.scene, proposals=min(cfg.scene.proposals, max(64, 2 * cfg.pairs)))
        t_start, cpu_start = self.clock(), self.budget_clock()
        roles = [self.cell_roles]
        if sc.roles != "cell":
            roles.append(self.cell_roles.swapped())
        st = _Run(roles, np.random.default_rng(cfg.seed))
        self.overlapping = self.paired = self.grippers_hit = 0
        # one-handed only: no handover batches (the one-arm candidates are geometric)
        batches = 0 if sc.strategy in ("direct", "placement") else sc.max_batches
        for b in range(batches):
            cf = st.cf
            spent, wall = self.budget_clock() - cpu_start, self.clock() - t_start
            if b > 0 and (
                cf >= sc.cf_target
                or (cf > 0 and b >= sc.feasible_batches)
                or (cf > 0 and sc.time_budget_s is not None and spent > sc.time_budget_s)
                or wall > sc.max_time_s
            ):
                break
            st.batches += 1
            self._batch(cfg, sc, st, b)
            if self._unreachable(st):  # nothing reachable for any arm: more cannot help
                break
        self.last_run = st  #: the state of the last run (its Candidates: st.tuples)
        return self._result(cfg, sc, st, t_start, log)

    def _batch(self, cfg: SamplerConfig, sc: SceneConfig, st: _Run, b: int) -> None:
        """One batch: proposals, screen, grasp quality, exact checks, tuples."""
        counts, timing, pools = st.counts, st.timing, st.pools
        # a use with no exact-feasible grasp yet gets more of its grasps checked, and more
        # proposals
        starved = {u: b > 0 and not any(pools[(u, a)].G for a in st.arms_for[u]) for u in USES}
        boost = {u: sc.starved_boost if starved[u] else 1 for u in USES}
        t0 = self.clock()
        G64, rows, geo = self._proposals(cfg, sc, st, b, starved)
        G = torch.as_tensor(G64, dtype=torch.float32)
        t1 = self.clock()
        timing["propose_s"] += t1 - t0
        passed = {}
        for u in USES:
            counts[f"{u}_proposed"] += len(rows[u])
            passed[u] = self.screen(u, self.T_obj[u] @ G64[rows[u]], st.arms_for[u], sc, counts)
        t2 = self.clock()
        timing["screen_s"] += t2 - t1
        conf, good = self._quality(cfg, sc, G64, G, rows, geo, passed, boost, counts)
        t3 = self.clock()
        timing["quality_s"] += t3 - t2
        partners = self._partners(st, G64, rows, good)
        for u in USES:
            T = self.T_obj[u] @ G64[rows[u]]
            for arm, idx in passed[u].items():
                idx = idx[good[rows[u][idx]]]
                self.check_grasps(u, arm, T, idx, conf[rows[u]], G64[rows[u]],
                                  pools[(u, arm)], sc, counts, boost[u],
                                  partners[u], sc.direct_place and starved[u])  # fmt: skip
        t3b = self.clock()
        timing["check_s"] += t3b - t3
        self._tuples(cfg, st.roles, pools, st.used, st.tuples, st.lost, st.rng, counts)
        timing["tuples_s"] += self.clock() - t3b

    def _proposals(self, cfg, sc, st: _Run, b: int, starved: dict):
        """The batch's object-frame grasps (n, 4, 4) float64, the rows of each use, and which
        rows are geometric candidates: the prior's proposals (plus antipodal candidates for
        a starved use), centred, rolled where starved, raised off supports."""
        s, counts = self.s, st.counts
        sizes = [sc.proposals * (sc.starved_proposals if starved[u] else 1) for u in USES]
        x, smc = self.propose(sc, cfg.seed * 7919 + b, sizes)
        st.smc.update(smc)
        G64 = _np64(s.prior.to_pose(x, s.sampler.feats).detach())
        rows = {"pick": np.arange(sizes[0]), "place": sizes[0] + np.arange(sizes[1])}
        if sc.geometric and any(starved.values()):
            G64, rows = self.add_geometric(G64, rows, starved, sc.geometric,
                                           cfg.seed * 7919 + b, counts)  # fmt: skip
        geo = np.arange(len(G64)) >= len(x)  # the geometric candidates' rows
        for u in USES:
            G64[rows[u]], n_c = self.centre(G64[rows[u]])
            if starved[u]:  # turned only where nothing was feasible: measured on 35 suite
                # tasks, turning every proposal changed the tuples of easy tasks for ones
                # that executed worse (4 of 35 lost)
                G64[rows[u]], n_roll = self.roll(G64[rows[u]], u, sc)
                counts[f"{u}_rolled"] += n_roll
            G64[rows[u]], n_up = self.raise_fingers(G64[rows[u]], u)
            counts[f"{u}_centred"] += n_c
            counts[f"{u}_raised"] += n_up
        return G64, rows, geo

    def _quality(self, cfg, sc, G64, G, rows, geo, passed, boost, counts):
        """Grasp quality of the screened candidates only: the discriminator (one call), then
        the labels' fatal reasons and pad tilt on the most confident ones (at most 4 keep
        per use, the clearest first). -> (confidence (n,), good (n,) bool)."""
        s = self.s
        cand = {}
        for u in USES:
            c = np.unique(np.concatenate([i for i in passed[u].values()]))
            c = c[np.argsort(-self.clearance[u][c], kind="stable")]
            c = self.unblocked(u, G64[rows[u]], c, 4 * sc.keep * boost[u], counts)
            cand[u] = rows[u][c]
        allc = np.concatenate([cand[u] for u in USES])
        conf = np.zeros(len(G64))
        if len(allc):
            P_obj = self.ctx.perception.P_object
            conf[allc] = s.disc.score(P_obj, G[allc].numpy().astype(np.float32), seed=cfg.seed)
        good = np.zeros(len(G64), bool)
        for u in USES:
            # the prior's proposals: the discriminator's floor, the most confident first;
            # the geometric candidates: the clearest first, and every label must pass (the
            # discriminator, trained on the prior's grasps, scores them low)
            cu, n_top = cand[u], 2 * sc.keep * boost[u]
            c = cu[~geo[cu] & (conf[cu] >= cfg.min_confidence)]
            n_low = int((~geo[cu]).sum()) - len(c)
            counts[f"{u}_grasp"] += n_low
            counts[f"{u}_grasp_confidence"] += n_low
            c = c[np.argsort(-conf[c], kind="stable")][:n_top]
            c = np.concatenate([c, cu[geo[cu]][:n_top]])
            if len(c):
                good[c[self._labels_pass(cfg, G64[c], geo[c], counts, u)]] = True
        return conf, good

    def _labels_pass(self, cfg, G, geo, counts, u) -> np.ndarray:
        """Which grasps G pass the labels (every reason for geometric candidates, the fatal
        ones for the prior's) and the pad tilt; counts what failed."""
        lab = self.s.labeler.label(G)
        tilt = np.degrees(np.arccos(np.clip(lab.cos_cone, -1.0, 1.0)))
        bad = np.where(geo, lab.reason != 0, np.isin(lab.reason, self.fatal))
        g = ~bad & (tilt <= cfg.max_pad_tilt_deg)
        counts[f"{u}_grasp"] += int((~g).sum())
        counts[f"{u}_grasp_tilt"] += int((~bad & (tilt > cfg.max_pad_tilt_deg)).sum())
        for r in np.unique(lab.reason[bad]):
            counts[f"{u}_grasp_{REASONS[r]}"] += int(((lab.reason == r) & bad).sum())
        return g

    def _partners(self, st: _Run, G64, rows, good) -> dict:
        """When every pick / place pair so far had overlapping grippers: per use, the other
        use's feasible grasps and this batch's good candidates (object frame, widths), so
        the grasps that clear one of them are checked first; else None per use."""
        partners = {u: None for u in USES}
        if not (st.cf == 0 and self.paired > 0 and self.grippers_hit >= self.paired):
            return partners
        stroke = self.s.filter.stroke
        for u, o in zip(USES, USES[::-1], strict=True):
            Gs = [g for a in st.arms_for[o] for g in st.pools[(o, a)].G]
            ws = [c.width for a in st.arms_for[o] for c in st.pools[(o, a)].check]
            new = rows[o][good[rows[o]]]
            if len(new):
                span, _ = self._span(torch.as_tensor(G64[new], dtype=torch.float32))
                Gs += list(G64[new])
                ws += np.minimum(2 * span.numpy(), stroke).tolist()
            if Gs:
                partners[u] = (np.stack(Gs[::-1]), np.array(ws[::-1]))
        return partners

    def _unreachable(self, st: _Run) -> bool:
        """Some use has proposals past the screen and none reachable by any arm."""
        c = st.counts

        def screened_out(u):  # proposals the screen rejected before any IK
            return sum(c[f"{u}_{k}"] for k in ("sdf", "fingers", "gripper"))

        return any(
            all(c[f"{u}_{a}_ik"] >= c[f"{u}_proposed"] - screened_out(u) for a in st.arms_for[u])
            and c[f"{u}_proposed"] > screened_out(u)
            for u in USES
        )

    def _result(self, cfg, sc, st: _Run, t_start: float, log) -> Selection:
        t_rank = self.clock()
        counts, timing = st.counts, st.timing
        sel = Selection(
            task=self.ctx.scene.task.name,
            mode=cfg.mode,
            seed=cfg.seed,
            settings={
                "pairs": cfg.pairs,
                "max_pad_tilt_deg": cfg.max_pad_tilt_deg,
                "scene": {k: getattr(sc, k) for k in sc.__dataclass_fields__ if k != "resample"}
                | {"resample": None if sc.resample is None else vars(sc.resample)},
            },
            feasible=False,
            cf=st.cf,
            n=len(st.tuples),
            lost=st.lost,
        )
        counts["pairs"], counts["pairs_overlap"] = self.paired, self.overlapping
        counts["pairs_grippers_hit"] = self.grippers_hit
        sel.screen = dict(counts) | {"batches": st.batches,
                                     **{f"smc_{k}": v for k, v in st.smc.items()}}  # fmt: skip
        terms = self._terms(st.tuples, cfg.params)
        if terms:
            sel.mean_terms = {k: float(np.mean(v)) for k, v in terms.items()}
        found = {"handover": [t for t in st.tuples if t.ok]} if batches_ran(sc) else {}
        if sc.strategy in ("direct", "auto"):
            t_d = self.clock()
            found["direct"] = self.direct_tuples(cfg, sc, st)
            timing["direct_s"] = self.clock() - t_d
            sel.cf += len(found["direct"])
            sel.n += counts["direct_checked"]

        def dense_ends() -> dict:
            t_e = self.clock()
            out = self.end_check(cfg, sc, st, want=sc.placement_keep)
            timing["end_check_s"] = self.clock() - t_e
            return out

        ends = None
        if sc.strategy == "auto" and not any(found.values()) and sc.end_candidates:
            # neither a handover nor one arm: each end checked densely first; an end with no
            # free grasp for any arm ends every strategy, a placement included (it picks at
            # the one and places at the other), so none is searched (an out-of-reach target
            # took 18 s of placement search to say so)
            ends = dense_ends()
        blocked = ends is not None and any(not e["free"] for e in ends.values())
        # a placement where asked for, or (auto) where neither a handover nor one arm can
        if sc.strategy == "placement" or (
            sc.strategy == "auto" and not any(found.values()) and not blocked
        ):
            t_p = self.clock()
            found["placement"] = self.placement_tuples(cfg, sc, st)
            timing["placement_s"] = self.clock() - t_p
            sel.cf += len(found["placement"])
            sel.n += counts["placement_checked"]
        if not any(found.values()) and sc.end_candidates and not blocked:
            # nothing feasible: each end checked densely (if not yet); where the start has
            # free picks the selection's candidates missed (a grasp family 1 in 500 of them),
            # a placement from those (set down, then picked up again or handed over)
            ends = dense_ends() if ends is None else ends
            picks = ends["pick"]["G"]
            if sc.strategy in ("auto", "placement") and picks and ends["place"]["free"]:
                t_p = self.clock()
                found["placement"] = self.placement_tuples(cfg, sc, st, grasps=np.stack(picks))
                timing["placement_s"] += self.clock() - t_p
                sel.cf += len(found["placement"])
        sel.screen |= {k: v for k, v in counts.items()
                       if k.startswith(("direct", "placement", "end_"))}  # fmt: skip
        if any(found.values()):
            self._choose(sel, found, sc)
            sel.feasible = True
            handover = found.get("handover", [])
            if log is not None and handover:
                self._log_final(log, handover)
        elif ends is not None and (why := self.end_reason(ends)):
            # an end no grasp can take: no strategy can do the task (the selection's own
            # counts would blame its candidates' quality, or the other end)
            sel.reason = {"direct": "no feasible one-arm tuple: ",
                          "placement": "no feasible placement: "}.get(
                              sc.strategy, "no feasible tuple: ") + why  # fmt: skip
        elif sc.strategy == "direct":
            sel.reason = "no feasible one-arm tuple: " + self.direct_reason(counts)
        elif sc.strategy == "placement":
            sel.reason = "no feasible placement: " + self.placement_reason(counts)
        else:
            sel.reason = "no feasible tuple: " + self.reason(sel, counts, st.arms_for)
            if sc.strategy == "auto":
                where = [{"pick": "at the pick", "place": "at the place"}[u]
                         for u, e in (ends or {}).items() if not e["free"]]  # fmt: skip
                placement = (f"not searched: a dense check of {sc.end_candidates} candidate "
                             f"grasps finds none free for either arm {' or '.join(where)}, "
                             "where every strategy must grasp" if blocked
                             else self.placement_reason(counts))  # fmt: skip
                sel.reason += f"; one arm: {self.direct_reason(counts)}; placement: {placement}"
        t_end = self.clock()
        timing["rank_s"] = t_end - t_rank
        sel.timings = {"context_s": self.s.context_s, "sample_s": timing["propose_s"],
                       "filter_s": timing["screen_s"] + timing["check_s"] + timing["tuples_s"],
                       "rank_s": timing["rank_s"] + timing["quality_s"],
                       "total_s": t_end - t_start}  # fmt: skip
        sel.timings |= {k: float(v) for k, v in timing.items()}
        return sel

    def _terms(self, tuples, params) -> dict:
        """The method's energy terms of the checked tuples (per role context), numpy."""
        out: dict[str, list] = {}
        for roles in {t.roles for t in tuples}:
            ts = [t for t in tuples if t.roles == roles]
            ctx = self.role_ctx(*roles)
            f32 = {k: torch.as_tensor(np.stack([getattr(t, k) for t in ts]), dtype=torch.float32)
                   for k in ("G_pk", "G_pl", "pk", "ho", "rg", "pl")}  # fmt: skip
            b = KeyPoseBatch(*(f32[k] for k in ("G_pk", "G_pl", "pk", "ho", "rg", "pl")))
            with torch.no_grad():
                terms = all_terms(ctx, b, params, self.s.ik)
            for t, k in zip(ts, range(len(ts)), strict=True):
                t.terms = {n: float(v[k]) for n, v in terms.items()}
            for n, v in terms.items():
                out.setdefault(n, []).extend(v.numpy().tolist())
        return out

    def _choose(self, sel, found: dict, sc: SceneConfig) -> None:
        """The tuples of each strategy (found: strategy -> feasible Candidates) ranked; with
        several, the strategy whose best tuple has the shortest estimated cycle time first
        (joint travel the tie-break), the others' after it (motion's alternatives)."""
        ranked = [r for r in (self._rank(f, sc) for f in found.values()) if r]
        if len(ranked) > 1:
            est = {r[0][0].strategy: cycle_estimate(self.ctx.scene.cell, r[0][0]) for r in ranked}
            sel.extra["cycle_estimate_s"] = est
            ranked.sort(key=lambda r: (est[r[0][0].strategy], r[0][1]))
        first = ranked[0]
        best, travel, comp = first[0]
        # motion's tries (the chosen and 9 alternatives): the cheapest strategy's best
        # PER_STRATEGY, then each other's, then the rest in the same order (10 tuples of one
        # strategy ahead would leave the others untried: suite_easy_01 lost its plan to 10
        # one-arm tuples whose approach to the place touched the stand)
        head = [c for r in ranked for c, _, _ in r[:PER_STRATEGY]]
        tail = [c for r in ranked for c, _, _ in r[PER_STRATEGY:]]
        sel.tuples = [c.chosen() for c in (head + tail)[:10]]
        cell = self.ctx.scene.cell
        if sc.half_turn and half_turn.applies(cell):
            turned = [half_turn.fastest_turns(cell, t) for t in sel.tuples]
            sel.tuples = [t for t, _ in turned]
            sel.extra["half_turn"] = turned[0][1]
        sel.energies = dict(best.terms) | {"travel": travel}
        sel.extra["grip"] = dict(best.grip)
        sel.composite = comp
        sel.extra["strategy"] = best.strategy
        if best.stages:
            sel.extra["intermediate"] = [c.objects[1].tolist() for c in best.stages[:-1]]

    def _rank(self, feas: list[Candidate], sc: SceneConfig) -> list[tuple]:
        """[(candidate, joint travel, composite)] best first (at most 10)."""
        if not feas:
            return []
        travel = np.array([tuple_travel(t) for t in feas])
        conf = np.array([(t.conf[0] + t.conf[1]) / 2 for t in feas])
        comp = sc.w_conf * _norm(conf) + (1 - sc.w_conf) * (1 - _norm(travel))
        if sc.roles == "prefer":
            comp = comp + sc.role_bonus * np.array([t.roles == self.cell_roles for t in feas])
        # direct places after the others: the motion plans into the place and out of it
        # without the straight approach and retreat
        comp = comp - 2.0 * np.array([t.place.direct for t in feas])
        # the grip margins: of every tuple when they rank, else of the 10 kept only (0.2 s
        # for the cup's 182)
        if sc.w_stability > 0:
            margins = self._set_grip(feas)
            comp = comp - sc.w_stability * stability_penalty(margins["torque"],
                                                             sc.stability_margin)  # fmt: skip
        order = np.argsort(-comp, kind="stable")[:10]
        if sc.w_stability <= 0:
            self._set_grip([feas[k] for k in order])
        return [(feas[k], float(travel[k]), float(comp[k])) for k in order]

    def _set_grip(self, tuples) -> dict:
        """The grip margins of tuples, each one's in its Candidate.grip."""
        margins = self.grip_margins(tuples)
        for t, k in zip(tuples, range(len(tuples)), strict=True):
            t.grip = {n: float(v[k]) for n, v in margins.items()}
        return margins

    def grip_margins(self, tuples) -> dict:
        """planner.selection.stability.tuple_margins of tuples, with the task's object."""
        if self._grip is None:
            scene = self.ctx.scene
            b = scene.object_body
            self._grip = (np.asarray(scene.model.body_ipos[b], float),
                          float(scene.model.body_mass[b]), GripModel.from_gripper())  # fmt: skip
        com, mass, grip = self._grip
        return tuple_margins(self.s.labeler, tuples, com, mass, grip)

    def _log_final(self, log, feas) -> None:
        f32 = {k: torch.as_tensor(np.stack([getattr(t, k) for t in feas]), dtype=torch.float32)
               for k in ("pk", "ho", "rg", "pl")}  # fmt: skip
        b = KeyPoseBatch(None, None, f32["pk"], f32["ho"], f32["rg"], f32["pl"])
        log(1, 0, 0, b, None)


#: tuples of each strategy among motion's first tries when several strategies are feasible
PER_STRATEGY = 5


def batches_ran(sc: SceneConfig) -> bool:
    """The selection looked for handover tuples (its batches)."""
    return sc.strategy in ("handover", "auto")
