"""Selection end to end: guided sampling -> exact filter -> ranking -> a typed Selection."""

from __future__ import annotations

import time

import numpy as np

from planner.handoff import ChosenTuple, KeyPoses, MotionConfig, Roles
from planner.kinematics.pose import orthonormal
from planner.selection.context import SelectionContext, build_context
from planner.selection.filter import STAGES, TupleFilter
from planner.selection.result import Selection, _norm
from planner.selection.sampler import BASELINE, SCENE, GuidedSampler, SamplerConfig

W_CONF, W_PLAN = 0.4, 0.6  #: composite = 0.4 conf_norm + 0.6 (1 - planning_norm)


class Selector:
    """Holds the models and a task context; `select(cfg)` runs one selection."""

    def __init__(
        self,
        task,
        prior=None,
        ik=None,
        disc=None,
        ctx: SelectionContext | None = None,
        motion: MotionConfig | None = None,
    ):
        """motion: the motion configuration the plan will use; the filter checks the poses
        (and pre-poses) it implies. One instance is shared with the SequencePlanner."""
        from planner.grasp import Discriminator, GraspPrior
        from planner.kinematics import SubnetIK

        t0 = time.perf_counter()
        self.ctx = ctx or build_context(task)
        self.prior = prior or GraspPrior.load()
        self.ik = ik or SubnetIK.load(T_flange_grasp=self.ctx.scene.cell.T_flange_grasp)
        self.disc = disc or Discriminator.load()
        self.sampler = GuidedSampler(self.ctx, self.prior, self.ik)
        self.motion = motion or MotionConfig()
        self.filter = TupleFilter(self.ctx.scene, self.ctx.perception.P_object, self.motion)
        from planner.grasp.labels import REASONS, GraspLabeler
        from planner.grasp.objects import from_trimesh_parts

        #: label reasons that make a grasp fail for sure: the pads miss the object, it does
        #: not fit the stroke, the gripper penetrates it (friction, contact area and centring
        #: are conservative tests that physics often passes: the discriminator weighs those)
        self.fatal = [REASONS.index(r) for r in ("miss", "too_wide", "collision")]
        task_ = self.ctx.scene.task
        self.labeler = GraspLabeler(
            from_trimesh_parts(task_.name, task_.object_parts(), task_.object_mass)
        )
        self.sampler.grasp_object = self.labeler.obj  # for proposals "antipodal"
        self.context_s = time.perf_counter() - t0
        self._scene = self._baseline = None

    def derived(self, T_init: np.ndarray, T_target: np.ndarray) -> Selector:
        """A selector of the same task with the object starting at T_init and ending at
        T_target (a composite's stage), sharing the models and the scene's clouds and SDF."""
        from dataclasses import replace

        from planner.selection.context import _t

        ctx, P = self.ctx, self.ctx.perception.P_object
        task = replace(ctx.scene.task, T_world_object_init=np.array(T_init, float),
                       T_world_object_target=np.array(T_target, float))  # fmt: skip
        per = replace(ctx.perception, P_initial=P @ T_init[:3, :3].T + T_init[:3, 3],
                      P_target=P @ T_target[:3, :3].T + T_target[:3, 3])  # fmt: skip
        sub = replace(ctx, scene=replace(ctx.scene, task=task), perception=per,
                      T_init=_t(T_init), T_target=_t(T_target))  # fmt: skip
        return Selector(task, prior=self.prior, ik=self.ik, disc=self.disc, ctx=sub,
                        motion=self.motion)  # fmt: skip

    def select(self, cfg: SamplerConfig, log=None) -> Selection:
        """One selection in cfg.mode: the method's (Algorithm 1), `scene` or the baseline."""
        if cfg.mode == SCENE:
            from planner.selection.scene import SceneSelection

            if self._scene is None:
                self._scene = SceneSelection(self)
            return self._scene.run(cfg, log=log)
        if cfg.mode == BASELINE:
            return self._baseline_selection(cfg)
        return self._method(cfg, log)

    def _baseline_selection(self, cfg: SamplerConfig) -> Selection:
        """The adapted ReorientBot baseline as a Selection (one tuple, no configurations:
        it checks single poses only, so motion solves every configuration)."""
        from planner.selection.baseline import ReorientBotBaseline

        if self._baseline is None:
            self._baseline = ReorientBotBaseline(self.ctx, self.prior, disc=self.disc)
        r = self._baseline.run(cfg.seed)
        sel = Selection(
            task=self.ctx.scene.task.name, mode=BASELINE, seed=cfg.seed,
            settings={"n": self._baseline.n}, feasible=r.key_poses is not None, cf=r.cf,
            n=r.checked, timings={"context_s": self.context_s, "total_s": r.time_s},
            extra={"score": r.score, "combinations": r.combinations,
                   "ik_feasible": r.ik_feasible},
        )  # fmt: skip
        if r.key_poses is None:
            sel.reason = f"no collision-free combination among {r.checked} checked"
        else:
            T0, T1 = (
                self.ctx.scene.task.T_world_object_init,
                self.ctx.scene.task.T_world_object_target,
            )
            G_pk, G_pl = np.linalg.inv(T0) @ r.key_poses.pk, np.linalg.inv(T1) @ r.key_poses.pl
            sel.tuples = [ChosenTuple(r.key_poses, Roles(self.ctx.holding, self.ctx.receiving),
                                      G_pk=G_pk, G_pl=G_pl)]  # fmt: skip
        return sel

    def _grasp_gate(self, out, fr, cfg: SamplerConfig) -> None:
        """Grasp quality of the filter's survivors, geometrically (the labels of the grasp
        data): fatal reasons and pad tilt remove a survivor (counted as pk_ / pl_grasp)."""
        for key, G_ in (("pk", out.G_pk), ("pl", out.G_pl)):
            idx = np.flatnonzero(fr.feasible)
            if len(idx):
                lab = self.labeler.label(G_.numpy().astype(float)[idx])
                tilt = np.degrees(np.arccos(np.clip(lab.cos_cone, -1.0, 1.0)))
                ok = ~np.isin(lab.reason, self.fatal) & (tilt <= cfg.max_pad_tilt_deg)
                fr.feasible[idx[~ok]] = False
                fr.lost[f"{key}_grasp"] = int((~ok).sum())
            else:
                fr.lost[f"{key}_grasp"] = 0

    def _method(self, cfg: SamplerConfig, log=None) -> Selection:
        """Algorithm 1 in one of the method's modes, the exact filter, the ranking."""
        t0 = time.perf_counter()
        out = self.sampler.run(cfg, log=log)
        t1 = time.perf_counter()
        b = out.batch
        W = {k: orthonormal(getattr(b, k).detach().numpy()) for k in ("pk", "ho", "rg", "pl")}
        fr = self.filter.run(W["pk"], W["ho"], W["rg"], W["pl"])
        t2 = time.perf_counter()
        terms = {k: v.numpy().astype(float) for k, v in out.terms.items()}
        P = self.ctx.perception.P_object
        G = np.concatenate([out.G_pk.numpy(), out.G_pl.numpy()]).astype(np.float32)
        conf = self.disc.score(P, G, seed=cfg.seed)
        N = cfg.pairs
        conf_pk, conf_pl = conf[:N], conf[N:]
        sel = Selection(
            task=self.ctx.scene.task.name,
            mode=cfg.mode,
            seed=cfg.seed,
            settings={
                "k": cfg.k,
                "mcmc": cfg.mcmc,
                "pairs": N,
                "weights": cfg.weights.as_dict(),
                "max_pad_tilt_deg": cfg.max_pad_tilt_deg,
            }
            | ({} if cfg.proposals == "prior" else {"proposals": cfg.proposals}),  # fmt: skip
            feasible=fr.cf > 0,
            cf=fr.cf,
            n=N,
            lost=dict(fr.lost),
            mean_terms={k: float(v.mean()) for k, v in terms.items()}
            | {"conf": float(conf.mean())},
        )
        self._grasp_gate(out, fr, cfg)
        sel.lost.update(pk_grasp=fr.lost["pk_grasp"], pl_grasp=fr.lost["pl_grasp"])
        confident = (conf_pk >= cfg.min_confidence) & (conf_pl >= cfg.min_confidence)
        sel.lost["low_confidence"] = int((fr.feasible & ~confident).sum())
        if (fr.feasible & confident).any():
            idx = np.flatnonzero(fr.feasible & confident)
            planning = terms["smooth"][idx] + terms["regrasp"][idx]
            c = (conf_pk[idx] + conf_pl[idx]) / 2
            comp = W_CONF * _norm(c) + W_PLAN * (1 - _norm(planning))
            order = idx[np.argsort(-comp)]
            best = int(order[0])
            roles = Roles(self.ctx.holding, self.ctx.receiving)
            G_pk, G_pl = out.G_pk.numpy().astype(float), out.G_pl.numpy().astype(float)
            sel.tuples = [
                ChosenTuple(
                    KeyPoses(*(W[k][j] for k in ("pk", "ho", "rg", "pl"))),
                    roles,
                    fr.q[j],
                    G_pk[j],
                    G_pl[j],
                    (float(conf_pk[j]), float(conf_pl[j])),
                )  # fmt: skip
                for j in order[:10]
            ]
            sel.energies = {k: float(v[best]) for k, v in terms.items()}
            sel.composite = float(comp.max())
        else:
            sel.feasible = False
            stages = (*STAGES, "pk_grasp", "pl_grasp", "low_confidence")
            worst = max(stages, key=lambda s: sel.lost[s])
            sel.reason = (
                f"no feasible tuple among {N}: lost per filter "
                + ", ".join(f"{s} {sel.lost[s]}" for s in stages if sel.lost[s])
                + f" (most at {worst})"
            )
        t3 = time.perf_counter()
        sel.timings = {"context_s": self.context_s, "sample_s": t1 - t0, "filter_s": t2 - t1,
                       "rank_s": t3 - t2, "total_s": t3 - t0}  # fmt: skip
        return sel
