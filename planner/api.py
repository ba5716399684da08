"""The planning API: `plan(task, PlanConfig) -> PlanResult`, what every caller uses.

    from planner.api import PlanConfig, plan
    res = plan("cup", PlanConfig(mode="full", seed=0))
    if res.ok:
        res.write("runs/cup/plan.json")
    else:
        print(res.reason)            # one line; res.attempts says what each try lost

One run: selection (the BiCompoDiff sampler in a mode, or the adapted ReorientBot
baseline) -> the filter's key configurations -> motion (SequencePlanner, from exactly those
configurations) -> a Plan with its metrics (docs/metrics.md) -> optionally a physics
rehearsal of the plan (`rehearse`, a callable the caller gives: executor.rehearse.Rehearser
executes it in a headless copy of the twin). When no tuple is feasible the next seed is
tried (`attempts`); when motion fails for the chosen tuple the next-ranked ones are tried
(`alternatives`), and when its rehearsal fails too (`PlanConfig.rehearse` rehearsals at
most). Every try is recorded in `PlanResult.attempts` with its reason.

`Planner(task, cfg)` keeps the models and the scene loaded for repeated runs (benchmarks);
`python -m planner plan`, `python -m executor sim` and the benchmarks all go through it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from planner.handoff import ChosenTuple, MotionConfig, same_grasp
from planner.motion import MotionError, MotionResult, SequencePlanner, build_plan
from planner.plan import Plan, write_plan
from planner.selection.result import Selection
from planner.selection.sampler import (
    CONFIGS,
    SCENE,
    SamplerConfig,
    check_strategy,
    default_attempts,
)
from planner.strategies import PERCEPTION, SCENE_DEFAULT

EXIT_OK, EXIT_MOTION, EXIT_INFEASIBLE, EXIT_REHEARSAL = 0, 3, 4, 5
IK_CHOICES = ("subnet", "analytic_fd")


@dataclass(frozen=True)
class PlanConfig:
    """Everything that decides a plan. Defaults: the `scene` selection; k, M, N are the
    method's Table I settings (used as such by its modes)."""

    #: scene (the scene-aware selection, default), full, ho, noebm, nomcmc (the method's
    #: Algorithm 1) or reorientbot (baseline)
    mode: str = "scene"
    k: int = 3  #: guided denoising steps
    mcmc: int = 5  #: MCMC refinements per guided step (M)
    pairs: int = 200  #: tuples optimised together (N)
    seed: int = 0  #: first seed
    #: seeds tried (seed, seed + 1, ...) until a tuple is feasible and planned; None: 4 for
    #: the method's modes, 1 for `scene` (it samples further batches itself, in its budget)
    attempts: int | None = None
    alternatives: int = 9  #: next-ranked tuples tried when motion fails for the chosen one
    #: planned tuples rehearsed in physics at most, when the caller gives a rehearsal
    #: (Planner.run(rehearse=...)); a tuple that fails its rehearsal is skipped and the next
    #: planned. 0: no rehearsal. Failed rehearsals do not count against `alternatives`
    rehearse: int = 3
    threads: int | None = 1  #: torch threads (1 is fastest on 2 shared cores; None: leave)
    sampler: SamplerConfig | None = None  #: full sampler settings (overrides mode/k/mcmc/pairs)
    #: the motion configuration (shared by the selection's filter and the motion); None:
    #: the Planner's (MotionConfig() by default)
    motion: MotionConfig | None = None
    trace: bool = True  #: keep the sampler's candidates per step (for the recording)
    #: IK the smoothness energy differentiates through: "subnet" (SubnetIK, the method) or
    #: "analytic_fd" (the analytic IK with finite-difference gradients: the paper's appendix)
    ik: str = "subnet"
    #: how the object is reoriented (the `scene` mode): auto (the cheapest feasible strategy
    #: by estimated cycle time), handover, direct (one arm picks and places) or placement;
    #: None: the mode's default (`auto` for scene, planner.strategies.SCENE_DEFAULT, or the
    #: `sampler`'s own when one is given; the method's modes and the baseline always hand
    #: over)
    strategy: str | None = None
    #: where the object's initial pose comes from: "truth" (the task file, perfect
    #: perception, as the method assumes) or "cameras" (the cell's depth cameras, rendered
    #: with their noise model, segmented against the known cell and registered:
    #: twin.perceive_cameras; plan() and the command lines take it, a Planner is built for
    #: one pose)
    perception: str = "truth"
    #: a folder of depth images from real cameras (twin.depth_files: cameras.yaml and 16-bit
    #: PNGs) to perceive the object from instead of rendering the cell's cameras; implies
    #: perception "cameras"
    depth_files: str | None = None

    def __post_init__(self):
        if self.depth_files is not None:
            object.__setattr__(self, "perception", "cameras")
        check_strategy(self.mode, self.strategy_used)
        if self.perception not in PERCEPTION:
            raise ValueError(f"perception must be one of {', '.join(PERCEPTION)}, "
                             f"got '{self.perception}'")  # fmt: skip
        if self.mode not in CONFIGS:
            raise ValueError(f"mode must be one of {', '.join(CONFIGS)}, got '{self.mode}'")
        if self.ik not in IK_CHOICES:
            raise ValueError(f"ik must be one of {', '.join(IK_CHOICES)}, got '{self.ik}'")
        if (self.attempts is not None and self.attempts < 1) or min(self.alternatives,
                                                                    self.rehearse) < 0:  # fmt: skip
            raise ValueError("attempts >= 1, alternatives >= 0 and rehearse >= 0 are required")

    @property
    def strategy_used(self) -> str:
        """The strategy asked for: `strategy`, or the mode's default."""
        if self.strategy is not None:
            return self.strategy
        if self.sampler is not None:
            return self.sampler.scene.strategy
        return SCENE_DEFAULT if self.mode == SCENE else "handover"

    @property
    def n_attempts(self) -> int:
        return self.attempts if self.attempts is not None else default_attempts(self.mode)

    def sampler_config(self, seed: int) -> SamplerConfig:
        if self.sampler is not None:
            sc = replace(self.sampler, seed=seed)
        else:
            sc = SamplerConfig(mode=self.mode, k=self.k, mcmc=self.mcmc, pairs=self.pairs,
                               seed=seed)  # fmt: skip
        if self.strategy_used != sc.scene.strategy:
            sc = replace(sc, scene=replace(sc.scene, strategy=self.strategy_used))
        return sc


def _moved(moved: dict) -> str:
    return ", ".join(f"{st} {mm:.0f} mm {deg:.0f} deg" for st, (mm, deg) in moved.items())


class RehearsalLessons:
    """What the failed rehearsals of one selection's tuples say of the tuples after them
    (Planner.run): a tuple the same as one that failed (ChosenTuple.signature: the same
    plan, the same physics, the same end) and a tuple that carries the object in a grasp
    the object slipped in (the rehearsal's `slip`: the hold it moved most in, twin.holds;
    planner.handoff.same_grasp: within 10 mm and 15 deg, the gripper's symmetry counted)
    go last: the same tuple is not planned again, one carrying a slipped grasp only after
    every other tuple (a slip can depend on the motion as well as on the grasp: on
    suite_medium_06 a pick that dropped the cup on one transfer carries it on another), so
    the rehearsals left go first to tuples that differ where the last ones failed."""

    def __init__(self):
        self.failed: dict[bytes, int] = {}  #: signature -> the rank that failed
        self.slipped: list[tuple[int, str, np.ndarray]] = []  #: (rank, grip, G_object)

    def learn(self, rank: int, chosen: ChosenTuple, slip: dict | None) -> None:
        self.failed.setdefault(chosen.signature(), rank)
        if slip and slip.get("G_object") is not None:
            G = np.asarray(slip["G_object"], float)
            self.slipped.append((rank, str(slip.get("grip", "a grip")), G))

    def why_repeat(self, chosen: ChosenTuple) -> str:
        """One line when the tuple is the same as one that failed (its rehearsal would end
        alike), else ''."""
        k = self.failed.get(chosen.signature()) if self.failed else None
        return "" if k is None else f"the same tuple as tuple {k}, which failed in physics"

    def why_slipped(self, chosen: ChosenTuple) -> str:
        """One line when the tuple carries the object in a grasp it slipped in, else ''."""
        for rank, grip, G in self.slipped:
            if any(same_grasp(G, g) for g in chosen.held_grasps):
                return (f"it carries the object in the grasp it slipped in with tuple {rank} "
                        f"('{grip}')")  # fmt: skip
        return ""

    def repeats(self, chosen: ChosenTuple) -> bool:
        return bool(self.why_repeat(chosen))

    def why_skip(self, chosen: ChosenTuple) -> str:
        """'' when the tuple is worth a rehearsal now, else one line why not."""
        return self.why_repeat(chosen) or self.why_slipped(chosen)


@dataclass(frozen=True)
class Attempt:
    """One try: a selection (tuple_rank None), the motion of one ranked tuple, its
    rehearsal, or a tuple not planned after the rehearsals before it (`skipped`)."""

    seed: int
    stage: str  #: "selection", "motion", "rehearsal" or "skipped"
    ok: bool
    reason: str = ""  #: why it failed (one line), empty when it did not
    tuple_rank: int | None = None  #: 0: the best-ranked tuple


@dataclass
class PlanResult:
    plan: Plan | None
    selection: Selection | None  #: the last Selection
    attempts: list[Attempt]
    trace: dict | None = None  #: the sampler's candidates of the planned seed (.npz arrays)
    selection_time_s: float = 0.0  #: [s] the planned seed's selection (or the last one)
    motion_time_s: float = 0.0  #: [s] motion generation of the planned seed (all its tries)
    wall_s: float = 0.0  #: [s] the whole call
    #: the camera estimate the plan started from (twin.perceive_cameras.PoseEstimate), None
    #: with perfect perception
    perception: object = None

    @property
    def ok(self) -> bool:
        return self.plan is not None

    @property
    def feasible(self) -> bool:
        """Some selection found a feasible tuple."""
        return any(a.stage == "motion" for a in self.attempts)

    @property
    def rehearsed_out(self) -> list[Attempt]:
        """The planned tuples whose rehearsal in physics failed."""
        return [a for a in self.attempts if a.stage == "rehearsal" and not a.ok]

    @property
    def exit_code(self) -> int:
        if self.ok:
            return EXIT_OK
        if self.rehearsed_out:
            return EXIT_REHEARSAL
        return EXIT_MOTION if self.feasible else EXIT_INFEASIBLE

    @property
    def reason(self) -> str:
        """One line: empty when planned, else why not."""
        if self.ok:
            return ""
        rehearsed = self.rehearsed_out
        if rehearsed:
            return (
                f"{len(rehearsed)} planned tuples failed their rehearsal in the twin's physics; "
                f"first: {rehearsed[0].reason}"
            )
        motion = [a for a in self.attempts if a.stage == "motion"]
        if motion:
            return (
                f"motion generation failed for all {len(motion)} ranked tuples tried; first: "
                f"{motion[0].reason}"
            )
        sel = [a for a in self.attempts if a.stage == "selection"]
        return sel[-1].reason if sel else "nothing was tried"

    def summary(self) -> str:
        """One line: the plan's headline metrics (or why there is none)."""
        if self.plan is None:
            return f"no plan: {self.reason}"
        m = self.plan.metrics
        return (
            f"[plan] Traj delta {m['traj_delta_rad']:.2f} rad | Traj len {m['traj_len_m']:.2f} m"
            f" | Dur {m['dur_s']:.2f} s | plan {m['plan_duration_s']:.1f} s long | motion "
            f"{self.motion_time_s:.2f} s"
        )

    def write(self, path: str | Path) -> Path:
        """plan.json + plan.npz (+ plan.trace.npz when there is a trace), atomically."""
        if self.plan is None:
            raise ValueError(f"no plan to write: {self.reason}")
        out = write_plan(self.plan, path)
        import io

        from twin.files import atomic_write

        if self.trace:
            buf = io.BytesIO()
            np.savez_compressed(buf, **self.trace)
            atomic_write(Path(out).with_suffix(".trace.npz"), buf.getvalue())
        if self.perception is not None:  # what the cameras saw, for the recording
            est = self.perception
            arrays = {f"depth_{k}": v.astype(np.float32) for k, v in est.depths.items()}
            arrays |= {f"cloud_{k}": np.asarray(v, np.float32) for k, v in est.clouds.items()}
            arrays["T_world_object_estimate"] = np.asarray(est.T_world_object, float)
            buf = io.BytesIO()
            np.savez_compressed(buf, **arrays)
            atomic_write(Path(out).with_suffix(".perception.npz"), buf.getvalue())
        return out


Log = Callable[[str], None]


def _quiet(_msg: str) -> None:
    pass


class Planner:
    """The models, scene and motion planner of one task, loaded once; `run(cfg)` plans."""

    def __init__(self, task, motion: MotionConfig | None = None, selector=None,
                 perception: dict | None = None):  # fmt: skip
        """task: a built-in task name, a task file path or a Task. motion: the motion
        configuration shared by the selection filter and the motion planner (one instance).
        perception: where the task's object pose came from the cameras, the estimate's
        record (perception_scores); every plan then carries it (settings "perception",
        scores "perception"), so a rehearsal replays it in the world the cameras saw and the
        final pose counts modulo the object's symmetries."""
        from planner.selection import Selector

        self.perception = perception
        self.motion = motion or MotionConfig()
        self.selector = selector or Selector(task, motion=self.motion)
        ctx = self.selector.ctx
        self.scene = ctx.scene
        self.sequence = SequencePlanner(self.scene, ctx.perception.P_object, self.motion)
        self._selectors = {"subnet": self.selector}

    def use_motion(self, motion: MotionConfig | None) -> None:
        """Plan with this motion configuration from now on (None: keep the current one): the
        selections' filters and the motion planner are rebuilt on it, so what the filter
        checks is still what motion does."""
        if motion is None or motion is self.motion or motion.same_as(self.motion):
            return
        from planner.selection.filter import TupleFilter

        self.motion = motion
        for s in self._selectors.values():
            s.motion = motion
            s.filter = TupleFilter(s.ctx.scene, s.ctx.perception.P_object, motion)
            s._scene = None  # the scene mode keeps poses derived from the motion config
        self.sequence = SequencePlanner(self.scene, self.selector.ctx.perception.P_object, motion)

    def selector_for(self, ik: str):
        """The selector whose smoothness energy uses this IK (the models and context shared)."""
        if ik not in self._selectors:
            from planner.kinematics.fd import AnalyticFDIK
            from planner.selection import Selector

            s = self.selector
            self._selectors[ik] = Selector(
                self.task, prior=s.prior, disc=s.disc, ctx=s.ctx, motion=self.motion,
                ik=AnalyticFDIK(self.scene.cell.T_flange_grasp),
            )  # fmt: skip
        return self._selectors[ik]

    @property
    def task(self):
        return self.scene.task

    def select(self, cfg: PlanConfig, seed: int, log: Log = _quiet):
        """One selection at `seed` -> (Selection, the sampler's trace arrays or None)."""
        from planner.recording import SelectionTrace

        self.use_motion(cfg.motion)
        sc = cfg.sampler_config(seed)
        log(f"[select] {self.task.name}: mode {sc.mode}, k {sc.k}, M {sc.mcmc}, N {sc.pairs}, "
            f"seed {seed}")  # fmt: skip
        trace = SelectionTrace() if cfg.trace else None
        sel = self.selector_for(cfg.ik).select(sc, log=trace)
        log(f"[select] {sel.summary()}")
        arrays = trace.arrays() if trace is not None and trace.steps else None
        if not sel.feasible:
            log(f"[select] {sel.reason}")
        elif sel.best is not None:
            e, c = sel.energies, sel.confidence
            terms = ", ".join(f"{k} {e[k]:.3f}" for k in ("smooth", "regrasp", "travel") if k in e)
            g = sel.extra.get("grip") or {}
            grip = (f", grip torque margin {g['torque']:.1f}, pad contact "
                    f"{100 * g['contact_area']:.0f} %" if g else "")  # fmt: skip
            log(f"[select] chosen: {sel.best.strategy}, {terms}, conf PK {c['pk']:.2f} PL "
                f"{c['pl']:.2f}{grip}")  # fmt: skip
        return sel, arrays

    def plan_tuple(self, chosen: ChosenTuple) -> MotionResult:
        """Motion for one chosen tuple, from its configurations (raises MotionError)."""
        return self.sequence.plan(chosen)

    def grasp_scores(self, t: ChosenTuple, seed: int) -> dict:
        """Discriminator confidence and pad contact area [%] of the tuple's PK and PL grasps:
        the selection's confidences where it gave them, else scored at the selection's seed."""
        s, task = self.selector, self.task
        kp = t.key_poses
        G_pk = t.G_pk if t.G_pk is not None else np.linalg.inv(task.T_world_object_init) @ kp.pk
        G_pl = t.G_pl if t.G_pl is not None else np.linalg.inv(task.T_world_object_target) @ kp.pl
        G = np.stack([G_pk, G_pl])
        conf = np.asarray(t.confidence, float)
        if not np.isfinite(conf).all():
            conf = s.disc.score(s.ctx.perception.P_object, G.astype(np.float32), seed=seed)
        ca = s.labeler.label(G).contact_area
        return {
            "pk_conf": float(conf[0]),
            "pl_conf": float(conf[1]),
            "pk_ca_pct": 100.0 * float(ca[0]),
            "pl_ca_pct": 100.0 * float(ca[1]),
        }

    def run(self, cfg: PlanConfig | None = None, log: Log | None = None,
            rehearse: Callable | None = None) -> PlanResult:  # fmt: skip
        """Selection, then motion for the ranked tuples until one plans (and, with
        `rehearse`, passes its rehearsal: rehearse(plan) -> an object with .ok, .reason and
        .as_dict(), executor.rehearse.Rehearser); further seeds (cfg.n_attempts) when none
        does."""
        cfg = cfg or PlanConfig()
        log = log or _quiet
        _set_threads(cfg)
        self.use_motion(cfg.motion)
        t_call = time.perf_counter()
        attempts: list[Attempt] = []
        sel = None
        sel_s = 0.0
        rehearsals = cfg.rehearse if rehearse is not None else 0
        for a in range(cfg.n_attempts):
            seed = cfg.seed + a
            t0 = time.perf_counter()
            sel, trace = self.select(cfg, seed, log)
            sel_s = time.perf_counter() - t0
            attempts.append(Attempt(seed, "selection", sel.feasible, sel.reason))
            t1 = time.perf_counter()
            failed_motion = failed_rehearsal = settles = 0
            lessons = RehearsalLessons()
            # (rank, tuple, {stage: (mm, deg)} when it is a ranked tuple settled after its
            # rehearsal, planner.settle; None for the ranked tuple itself, depth)
            pending = [(rank, t, None, 0) for rank, t in enumerate(sel.tuples)]
            deferred: list = []  # tuples carrying a slipped grasp: after all the others
            defer = True  # until the deferred ones are the pending ones
            while pending or deferred:
                if not pending:
                    pending, deferred, defer = deferred, [], False
                rank, chosen, moved, depth = pending.pop(0)
                if failed_motion > cfg.alternatives:
                    break
                label = "settled " * (moved is not None)
                if rehearsals and moved is None:
                    if why := lessons.why_repeat(chosen):
                        attempts.append(Attempt(seed, "skipped", False, why, rank))
                        log(f"[rehearse] tuple {rank} ({chosen.strategy}) not planned: {why}")
                        continue
                    # a slip can depend on the motion: such a tuple is tried last, not never
                    if defer and (why := lessons.why_slipped(chosen)):
                        deferred.append((rank, chosen, moved, depth))
                        log(f"[rehearse] tuple {rank} ({chosen.strategy}) deferred: {why}")
                        continue
                try:
                    motion = self.plan_tuple(chosen)
                except MotionError as e:
                    attempts.append(Attempt(seed, "motion", False, str(e), rank))
                    log(f"[plan] seed {seed} tuple {rank}: {e}")
                    failed_motion += moved is None
                    continue
                attempts.append(Attempt(seed, "motion", True, "", rank))
                motion_s = time.perf_counter() - t1
                plan = self._build(sel, chosen, motion, seed, rank, motion_s)
                if moved is not None:
                    plan.scores["settled"] = {
                        "after_rehearsals": depth,
                        "moved": {st: {"mm": mm, "deg": deg} for st, (mm, deg) in moved.items()},
                    }
                if rehearsals:
                    r = rehearse(plan)
                    attempts.append(Attempt(seed, "rehearsal", r.ok, r.reason, rank))
                    plan.scores["rehearsal"] = r.as_dict() | {"rejected": failed_rehearsal}
                    if not r.ok:
                        log(f"[rehearse] {label}tuple {rank} ({chosen.strategy}) fails in "
                            f"physics: {r.reason}")  # fmt: skip
                        lessons.learn(rank, chosen, getattr(r, "slip", None))
                        again = self._settle(chosen, r, depth, settles, rehearsals)
                        if again is not None:
                            settles += 1
                            pending.insert(0, (rank, again[0], again[1], depth + 1))
                            log(f"[rehearse] tuple {rank} planned again with the object where "
                                f"the grips left it in the hand ({_moved(again[1])})")  # fmt: skip
                            continue
                        failed_rehearsal += 1
                        if failed_rehearsal >= rehearsals:
                            break
                        continue
                    log(f"[rehearse] {label}tuple {rank} ({chosen.strategy}) executes in physics "
                        f"({r.wall_s:.1f} s; {failed_rehearsal} ranked down)")  # fmt: skip
                return PlanResult(
                    plan, sel, attempts, trace, sel_s, motion_s, time.perf_counter() - t_call
                )
            if a + 1 < cfg.n_attempts:
                log(f"[select] no plan with seed {seed}; trying seed {seed + 1}")
        return PlanResult(None, sel, attempts, None, sel_s, 0.0, time.perf_counter() - t_call)

    def _settle(self, chosen: ChosenTuple, r, depth: int, settles: int, rehearsals: int):
        """planner.settle.settled_tuple of a tuple whose rehearsal failed, when the grips
        moved the object in the hand and the tuple has settles left (MAX_SETTLES in a row,
        `rehearsals` per selection), else None."""
        from planner.settle import MAX_SETTLES, settled_tuple

        holds = getattr(r, "holds", ())
        if not holds or depth >= MAX_SETTLES or settles >= rehearsals:
            return None
        return settled_tuple(chosen, holds, self.scene.task.T_world_object_target)

    def _build(self, sel, chosen: ChosenTuple, motion: MotionResult, seed, rank, motion_s) -> Plan:
        scores = sel.plan_scores(rank)
        scores["segments"] = dict(motion.planners)  # segment -> how it was planned
        settings = {"mode": sel.mode, **sel.settings, "strategy": chosen.strategy}
        if self.perception is not None:
            settings["perception"] = "cameras"
            scores["perception"] = dict(self.perception)
        plan = build_plan(self.scene, chosen, motion, seed=seed, settings=settings,
                          scores=scores)  # fmt: skip
        plan.metrics.update(
            self.grasp_scores(chosen, seed),
            rg_cost=sel.energies.get("regrasp", float("nan")),
            cf=sel.cf,
            plan_time_s=sel.timings["total_s"],
            motion_time_s=motion_s,
        )
        return plan


def _set_threads(cfg: PlanConfig) -> None:
    if cfg.threads:
        import torch

        torch.set_num_threads(cfg.threads)


def perceived_task(task, seed: int = 0, depth_files=None):
    """The task with the object's initial pose as the cell's depth cameras see it ->
    (Task, PoseEstimate): rendered with the noise model at `seed` (or read from the depth
    set `depth_files`, twin.depth_files), segmented against the known cell, registered
    (twin.perceive_cameras.estimate_object_pose). The task file, its fixtures and the target
    are the file's: the plan refers to the same file."""
    from twin.perceive_cameras import estimate_object_pose
    from twin.task import Task, load_task

    t = task if isinstance(task, Task) else load_task(task)
    if depth_files is not None:
        from twin.depth_files import estimate_from_files

        est = estimate_from_files(t, depth_files, seed=seed)
    else:
        est = estimate_object_pose(t, seed=seed)
    return replace(t, T_world_object_init=np.asarray(est.T_world_object, float)), est


def perception_scores(task, est) -> dict:
    """What a plan records about the camera estimate it started from (Plan.scores)."""
    from twin.perceive_cameras import object_symmetries, pose_errors

    e_pos, e_ang = pose_errors(est.T_world_object, task.T_world_object_init,
                               object_symmetries(task))  # fmt: skip
    return {"source": "cameras", "fitness": float(est.fitness),
            "rmse_mm": 1000.0 * float(est.rmse_m), "timings_s": dict(est.timings_s),
            "lift_mm": 1000.0 * float(est.lift_m),
            "T_world_object_estimate": np.asarray(est.T_world_object).tolist(),
            # the estimate against the task file's pose (known here: the twin is the truth)
            "pos_err_mm": 1000.0 * e_pos, "angle_err_deg": e_ang}  # fmt: skip


def plan(task, cfg: PlanConfig | None = None, log: Log | None = None,
         rehearse: Callable | None = None) -> PlanResult:  # fmt: skip
    """Plan `task` (a built-in name or a task file path) end to end (rehearse: see
    Planner.run; cfg.perception "cameras": from the object's pose as the cameras see it).
    Raises TaskError or CellConfigError (one line) for bad input; planning failures are in
    the result."""
    from twin.suite.checks import pose_problem
    from twin.task import Task, TaskError, load_task

    cfg = cfg or PlanConfig()
    log = log or _quiet
    est = None
    truth = task if isinstance(task, Task) else load_task(task)
    problem = pose_problem(truth)  # 0.1 s of physics: a pose inside a fixture, a target in the air
    if problem:
        raise TaskError(truth.path, problem)
    if cfg.perception == "cameras" or cfg.depth_files is not None:
        task, est = perceived_task(truth, seed=cfg.seed, depth_files=cfg.depth_files)
        sc = perception_scores(truth, est)
        log(f"[perceive] object from the cameras: fitness {sc['fitness']:.2f}, rmse "
            f"{sc['rmse_mm']:.1f} mm, {sc['timings_s']['total']:.1f} s; against the task "
            f"file {sc['pos_err_mm']:.1f} mm, {sc['angle_err_deg']:.1f} deg")  # fmt: skip
        res = Planner(task, cfg.motion, perception=sc).run(cfg, log, rehearse)
        res.perception = est
        return res
    return Planner(truth, cfg.motion).run(cfg, log, rehearse)


def select(task, cfg: PlanConfig | None = None, log: Log | None = None, planner=None):
    """Selection only, seed after seed (cfg.n_attempts) until one is feasible ->
    (Selection, trace arrays or None, [Attempt])."""
    cfg = cfg or PlanConfig()
    log = log or _quiet
    _set_threads(cfg)
    planner = planner or Planner(task, cfg.motion)
    attempts, sel, trace = [], None, None
    for a in range(cfg.n_attempts):
        sel, trace = planner.select(cfg, cfg.seed + a, log)
        attempts.append(Attempt(cfg.seed + a, "selection", sel.feasible, sel.reason))
        if sel.feasible:
            break
    return sel, trace, attempts
