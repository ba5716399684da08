"""Algorithm 1 of the method: guided reverse diffusion with annealed MCMC.

PK and PL grasps are denoised in the object frame by the grasp prior (one batch of 2N
through eps, the object cloud encoded once) and mapped to the world by T_init and T_target;
HO starts from samples in the handover region and moves by energy gradients only.
For t > k: plain reverse diffusion. For t <= k: M refinements, each computing mu from eps,
adding -sum_i lambda_i grad C_i (at mu) and sigma_t z for PK/PL; only the M-th refinement
advances to t - 1. Modes: full (all gradients), ho (smoothness gradient only into HO),
noebm (no energy gradients), nomcmc (M = 1). SamplerConfig.proposals "antipodal" puts
geometric antipodal grasps in place of the prior's samples (a measure of the prior).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from planner.selection.context import SelectionContext
from planner.selection.energies import (
    EnergyParams,
    EnergyWeights,
    KeyPoseBatch,
    all_terms,
)
from planner.selection.resample import Particles, ResampleConfig
from planner.selection.tuple import pose_from_vec, regrasp_pose
from planner.strategies import SCENE_STRATEGIES

MODES = ("full", "ho", "noebm", "nomcmc")  #: the method's configurations (Algorithm 1)
SCENE = "scene"  #: the scene-aware selection (planner.selection.scene), the default
SELECTION_MODES = (*MODES, SCENE)
#: where the method's PK / PL grasps come from: the grasp prior's reverse diffusion (the
#: method), or geometric antipodal candidates (planner.grasp.labels.antipodal_candidates) that
#: the energies then move without the prior (SamplerConfig.proposals)
PROPOSALS = ("prior", "antipodal")
BASELINE = "reorientbot"  #: the adapted ReorientBot baseline (planner.selection.baseline)
CONFIGS = (*SELECTION_MODES, BASELINE)  #: every configuration a selection can run


def check_strategy(mode: str, strategy: str) -> None:
    """ValueError (one line) unless `mode` can plan with `strategy` (only `scene` can do
    anything but hand over)."""
    if strategy not in SCENE_STRATEGIES:
        raise ValueError(f"strategy must be one of {', '.join(SCENE_STRATEGIES)}, got '{strategy}'")
    if strategy != "handover" and mode != SCENE:
        raise ValueError(f"strategy '{strategy}' needs mode scene (mode {mode} always hands over)")


def default_attempts(mode: str) -> int:
    """Seeds tried by default until a tuple is feasible and planned: 1 for `scene` (it
    samples further batches itself, in its budget), 4 for the others."""
    return 1 if mode == SCENE else 4


ROLE_POLICIES = ("cell", "prefer", "any")


@dataclass(frozen=True)
class SceneConfig:
    """Settings of the `scene` mode (planner.selection.scene)."""

    #: grasps per use and batch (one prior call of pick and place candidates); at most 2 N
    #: (N = pairs, and at least 64)
    proposals: int = 384
    keep: int = 40  #: screened grasps checked exactly per use (pick / place) and arm
    handovers: int = 12  #: handover candidates per (pick, place) pair (6 -> 12: 4 % less travel)
    #: stop adding batches once this many tuples are feasible (20: enough for the ranking and
    #: the motion alternatives; a second batch costs 1-2 s of CPU)
    cf_target: int = 20
    #: once a tuple is feasible, at most this many batches in all (a count, not a clock: the
    #: same seed gives the same selection on a busy machine; a batch takes 1-2 s of CPU)
    feasible_batches: int = 2
    #: [s] of the selection's own CPU time: once a tuple is feasible, no further batch starts
    #: after this (None: no limit besides feasible_batches)
    time_budget_s: float | None = None
    #: [s] wall time: no further batch starts after this even when nothing is feasible yet (a
    #: task with no feasible tuple ends within it, plus the batch under way). A backstop: the
    #: batches (max_batches, 1-2 s of CPU each) bound the work; 10 s of wall time cut the
    #: search to one batch under a benchmark's load and lost three feasible suite tasks
    max_time_s: float = 30.0
    max_batches: int = 3
    #: a use (pick or place) with no exact-feasible grasp after a batch has this many times
    #: more of its screened grasps scored and checked exactly in the next (measured on two
    #: suite tasks whose places were blocked but for 1 in 300 grasps: x4 found them)
    starved_boost: int = 4
    #: and this many times more proposals (1: as many). Off: on the 7 suite tasks without a
    #: feasible tuple, 2 found none more and tripled the selection time (a cubby's picks:
    #: 6 of 23 000 prior samples pass the exact checks)
    starved_proposals: int = 1
    #: a starved use's proposals that do not clear the scene are tried at this many angles
    #: about their closing axis (SceneSelection.roll; 1: off). Off: under a cubby it turns
    #: 0 exact-feasible picks of 1536 into 44, but those are grasps the labels reject (the
    #: pads on a sliver of the cup); with 12 no suite task more was feasible, and turning
    #: every proposal lost 4 of 35 executions (other tuples on easy tasks)
    rolls: int = 1
    #: a starved use's batch also gets this many geometric grasps (antipodal candidates on
    #: the object's surface, planner.grasp.labels.antipodal_candidates) beside the prior's
    #: proposals, through the same centring, screen and exact checks, gated by every grasp
    #: label instead of the discriminator's floor (0: off): the prior, trained on its object
    #: families, rarely proposes the one narrow way in that a cubby or a ceiling leaves
    geometric: int = 1000
    #: once the places are starved (none feasible after a batch), a place without a free
    #: pre-place and retreat is accepted when its place pose is free holding and released
    #: (TupleFilter.place_check direct): the motion plans the move to the place itself and
    #: skips the retreat (suite_hard_16: a target near the right arm's base, every pre-place
    #: out of reach or against the other arm; 0 -> 198 feasible tuples, executed)
    direct_place: bool = True
    #: cell: only the cell config's (holding, receiving) roles; prefer: both assignments
    #: scored, the cell's get `role_bonus` in the ranking; any: both scored alike
    roles: str = "prefer"
    role_bonus: float = 0.15
    #: ranking: w_conf x the discriminator confidence + (1 - w_conf) x (1 - the joint travel
    #: PK -> HO + RG -> PL), each normalised over the feasible tuples. Measured (7 tasks, seed
    #: 0): the survivors' confidences are all 0.97-1.0, so confidence only breaks ties; 0.4
    #: -> 0.1 with 12 handover candidates lowers the chosen travel 6.14 -> 5.4 rad (-12 %)
    w_conf: float = 0.1
    #: ranking: minus w_stability x a penalty rising from 0 at a grip torque margin of
    #: `stability_margin` to 1 at none (planner.selection.stability: the pads' friction
    #: against the turn about the closing axis under gravity and the planned acceleration,
    #: the smallest over the grasps a tuple carries the object in). Off by default: on 42
    #: ranked tuples of 7 suite runs that lost objects (docs/stability.md) none had a margin
    #: under 3, and within a task the margin did not pick the tuple that executes
    w_stability: float = 0.0
    stability_margin: float = 3.0
    noise_scale: float = 0.7  #: reverse-step noise of the proposals (the prior's default)
    refine_steps: int = 2  #: final t = 1 steps of the proposals
    #: gradient step on the clean prediction's screen energy (0: resampling only; measured:
    #: the step adds little and doubles the proposal time)
    guide_step: float = 0.0
    resample: ResampleConfig | None = field(default_factory=ResampleConfig)
    #: [m] proposals whose gripper/wrist spheres keep this clearance from the scene (SDF,
    #: 2 cm voxels) are checked exactly first.
    #: Measured (cup, t_brick, seeds 0-2, one batch): -1 cm lets through picks whose
    #: fingertips touch the table (t_brick: 40 of 40 exact checks failed, 0 CF); +5 mm keeps
    #: 3/3 seeds feasible on both; +1 cm rejects 380 of 384 t_brick picks (thin brick)
    screen_clearance: float = 0.005
    #: [m] a proposal whose spheres go deeper than this into the scene SDF is rejected; those
    #: between -screen_tol and screen_clearance are checked exactly after the clear ones
    #: (in a bin the 2 cm SDF reads the floor close: bridge_brick's feasible picks are there)
    screen_tol: float = 0.01
    #: how the object is reoriented: handover (the method's sequence, the default), direct
    #: (one arm picks and places with the same grasp: planner.selection.scene_direct),
    #: placement (set down in a stable intermediate pose and picked up again:
    #: planner.selection.scene_placement) or auto (handover and direct, the one with the
    #: shorter estimated cycle time, joint travel the tie-break; a placement when neither
    #: has a feasible tuple)
    strategy: str = "handover"
    #: antipodal candidates tried one-handed (besides the feasible picks and places found)
    direct_candidates: int = 1000
    #: placement: intermediate poses screened (the object's stable resting poses on the
    #: table, at positions and turns about the vertical), and how many of the best-screened
    #: are checked exactly; tuples kept per intermediate pose and stage
    placement_poses: int = 240
    placement_checked: int = 6
    placement_keep: int = 3
    #: how the object is taken from the intermediate pose to the target, tried in this
    #: order until one gives tuples: "direct" (the arm that picks it up places it) and
    #: "handover" (picked up, handed over, placed: the scene mode's handover from there,
    #: one batch, for the best `placement_handover_poses` intermediate poses)
    placement_second: tuple = ("direct", "handover")
    placement_handover_poses: int = 2
    #: when nothing is feasible: antipodal candidates drawn on the object to check each end
    #: (the pick at the initial pose, the place at the target) densely and exactly, every arm
    #: (Reasons.end_check): an end that none of them can grasp is blocked for every strategy,
    #: and the reason says so; free picks it finds feed a placement (0: off). On three medium
    #: suite tasks with no plan the selection's notes named the wrong end (a bottle's pick,
    #: though only its place was blocked) or blamed its candidates' quality; 20 000 candidates
    #: found no free grasp at the two blocked ends either, and at suite_medium_00 3000 found
    #: the pick family (1 in 562) that its placement then planned and executed from
    end_candidates: int = 3000
    #: each grasp of the tuples handed to motion as it is or turned by pi about its approach
    #: axis (q6 + pi: the same grip for a gripper symmetric under that turn), whichever gives
    #: the shorter estimated cycle (planner.selection.half_turn; the cup one-armed in the fast
    #: profile: 6.41 -> 6.04 s home to home, the method's Traj delta unchanged). Off where the
    #: gripper or its mount is not symmetric
    half_turn: bool = True

    def __post_init__(self):
        if self.strategy not in SCENE_STRATEGIES:
            raise ValueError(f"strategy must be one of {', '.join(SCENE_STRATEGIES)}, "
                             f"got '{self.strategy}'")  # fmt: skip
        if not set(self.placement_second) <= {"direct", "handover"} or not self.placement_second:
            raise ValueError("placement_second must name direct and/or handover")
        if self.roles not in ROLE_POLICIES:
            raise ValueError(f"roles must be one of {', '.join(ROLE_POLICIES)}, got '{self.roles}'")
        if min(self.proposals, self.keep, self.handovers, self.max_batches,
               self.feasible_batches, self.starved_boost, self.starved_proposals,
               self.rolls, self.placement_poses, self.placement_checked,
               self.placement_keep) < 1 or min(self.geometric,
                                                self.end_candidates) < 0:  # fmt: skip
            raise ValueError(
                "proposals, keep, handovers, max_batches, feasible_batches, the starved boosts, "
                "rolls and the placement counts must be >= 1, geometric and end_candidates >= 0"
            )
        if not 0.0 <= self.w_conf <= 1.0 or self.starved_boost < 1:
            raise ValueError("0 <= w_conf <= 1 and starved_boost >= 1 are required")
        if self.w_stability < 0 or self.stability_margin <= 0:
            raise ValueError("w_stability >= 0 and stability_margin > 0 are required")


@dataclass(frozen=True)
class SamplerConfig:
    mode: str = "full"
    k: int = 3  #: guided steps (the last k of the reverse process)
    mcmc: int = 5  #: M refinements per guided step
    pairs: int = 200  #: N tuples
    seed: int = 0
    weights: EnergyWeights = field(default_factory=EnergyWeights)
    params: EnergyParams = field(default_factory=EnergyParams)
    max_step: float = 0.25  #: cap on one guidance step's norm (x space, per pose)
    min_confidence: float = 0.1  #: ranking keeps tuples whose PK and PL confidence reach this
    #: [deg] a grasp whose pad faces meet the object's faces at more than this is rejected:
    #: closing squeezes the faces flat and turns the object by about that angle in the hand,
    #: so it would no longer be where the later key poses expect it
    max_pad_tilt_deg: float = 10.0
    #: SMC resampling of the tuples between guided steps (None: off, the method)
    resample: ResampleConfig | None = None
    #: guidance at the clean-sample prediction for k < t <= guide_from (0: off, the method)
    guide_from: int = 0
    scene: SceneConfig = field(default_factory=SceneConfig)  #: settings of mode `scene`
    #: the method's modes: "prior" (the method: PK / PL from the prior's reverse diffusion) or
    #: "antipodal" (2 N geometric antipodal grasps on the object, closing axes within
    #: GEOMETRIC_CONE_DEG of the surface normal, take the place of the prior's samples at
    #: t = k; the k x M guided steps then move them by the same capped energy gradients with
    #: the prior's term off: no eps, so no 1 / sqrt(alpha) drift and no sigma_t noise, which
    #: without the prior's score would only diffuse them off the object. The handover
    #: samples, the filter, the grasp gate and the discriminator's ranking are unchanged.
    #: The gap benchmark's measure of the learned prior, benchmarks/gap.py)
    proposals: str = "prior"

    def __post_init__(self):
        if self.mode not in CONFIGS:
            raise ValueError(f"mode must be one of {', '.join(CONFIGS)}, got '{self.mode}'")
        if self.proposals not in PROPOSALS:
            raise ValueError(f"proposals must be one of {', '.join(PROPOSALS)}, "
                             f"got '{self.proposals}'")  # fmt: skip
        if self.k < 0 or self.mcmc < 1 or self.pairs < 1:
            raise ValueError("k >= 0, mcmc >= 1 and pairs >= 1 are required")


@dataclass
class SamplerOutput:
    G_pk: torch.Tensor  #: (N, 4, 4) object frame
    G_pl: torch.Tensor  #: (N, 4, 4) object frame
    ho: torch.Tensor  #: (N, 4, 4) world
    batch: KeyPoseBatch  #: the final tuples, world frame
    terms: dict  #: final energy terms, each (N,)
    evaluations: int  #: eps calls


def _cap(g: torch.Tensor, cap: float) -> torch.Tensor:
    n = g.norm(dim=-1, keepdim=True)
    return g * torch.clamp(cap / n.clamp_min(1e-12), max=1.0)


def tuple_energy(terms: dict) -> torch.Tensor:
    """Composite energy (N,) of tuples for resampling: the feasibility terms (collision,
    handover region and orientation, regrasp clearance; each ~0 when met) plus a small share
    of the smoothness [rad]."""
    return (
        terms["grasp_collision"]
        + terms["handover_collision"]
        + terms["handover_region"]
        + terms["handover_orientation"]
        + terms["regrasp"]
        + 0.05 * terms["smooth"]
    )


def sample_handover(ctx: SelectionContext, n: int, gen: torch.Generator) -> torch.Tensor:
    """HO vectors (n, 9): TCP uniform in the region, approach within ~45 deg of d."""
    u = torch.rand(n, 3, generator=gen) * 2 - 1
    tcp = ctx.ho_center + u * ctx.ho_half
    z = ctx.ho_dir + 0.6 * torch.randn(n, 3, generator=gen)
    z = z / z.norm(dim=-1, keepdim=True)
    x = torch.cross(z, torch.randn(n, 3, generator=gen), dim=-1)
    x = x / x.norm(dim=-1, keepdim=True)
    return torch.cat([tcp - ctx.tcp_z * z, x, z], dim=-1)


class GuidedSampler:
    def __init__(self, ctx: SelectionContext, prior, ik, feats=None, grasp_object=None):
        """grasp_object: the object's GraspObject (planner.grasp.objects), needed only for
        proposals "antipodal" (the Selector gives its labeler's)."""
        self.ctx, self.prior, self.ik = ctx, prior, ik
        self.feats = feats if feats is not None else prior.encode(ctx.perception.P_object)
        self.grasp_object = grasp_object

    def antipodal_x(self, n: int, seed: int) -> torch.Tensor:
        """n geometric antipodal grasps on the object as grasp vectors x (n, D) (the prior's
        representation only: a fixed map of the pose, no network)."""
        import numpy as np

        from planner.grasp.labels import antipodal_candidates
        from planner.selection.scene_base import GEOMETRIC_CONE_DEG

        if self.grasp_object is None:
            raise ValueError("proposals 'antipodal' need the sampler's grasp_object")
        rng = np.random.default_rng([int(seed), 2])
        parts, have = [], 0
        for _ in range(20):  # a draw keeps the surface points whose line meets an exit
            G = antipodal_candidates(self.grasp_object, n - have, rng,
                                     cone_deg=GEOMETRIC_CONE_DEG)  # fmt: skip
            parts.append(G)
            have += len(G)
            if have >= n:
                break
        else:
            raise ValueError(f"only {have} of {n} antipodal candidates on the object")
        T = torch.as_tensor(np.concatenate(parts)[:n], dtype=torch.float32)
        return self.prior.from_pose(T, self.feats)

    def tuples(self, x_pk, x_pl, v_ho) -> KeyPoseBatch:
        G_pk = self.prior.to_pose(x_pk, self.feats)
        G_pl = self.prior.to_pose(x_pl, self.feats)
        pk, pl = self.ctx.T_init @ G_pk, self.ctx.T_target @ G_pl
        ho = pose_from_vec(v_ho)
        rg = regrasp_pose(pk, ho, pl, self.ctx.T_init, self.ctx.T_target)
        return KeyPoseBatch(G_pk, G_pl, pk, ho, rg, pl)

    def energies(self, x_pk, x_pl, v_ho, cfg: SamplerConfig):
        """Weighted energies and their gradients (grad_pk, grad_pl, grad_ho) at the inputs."""
        w, mode = cfg.weights, cfg.mode
        x_pk = x_pk.detach().requires_grad_(True)
        x_pl = x_pl.detach().requires_grad_(True)
        v_ho = v_ho.detach().requires_grad_(True)
        terms = all_terms(self.ctx, self.tuples(x_pk, x_pl, v_ho), cfg.params, self.ik)
        other_pkpl = w.grasp_collision * terms["grasp_collision"] + w.regrasp * terms["regrasp"]
        other_ho = (
            w.handover_region * terms["handover_region"]
            + w.handover_orientation * terms["handover_orientation"]
            + w.handover_collision * terms["handover_collision"]
        )
        sm = terms["smooth"]
        gs_pk, gs_pl, gs_ho = torch.autograd.grad(sm.sum(), [x_pk, x_pl, v_ho], retain_graph=True)
        go_pk, go_pl = torch.autograd.grad(other_pkpl.sum(), [x_pk, x_pl], retain_graph=True)
        (go_ho,) = torch.autograd.grad(other_ho.sum(), [v_ho])
        s_pkpl = 0.0 if mode == "ho" else w.smooth_pkpl
        g_pk = s_pkpl * gs_pk + go_pk
        g_pl = s_pkpl * gs_pl + go_pl
        g_ho = w.smooth_ho * gs_ho + go_ho
        grads = [torch.nan_to_num(g) for g in (g_pk, g_pl, g_ho)]
        return {k: v.detach() for k, v in terms.items()}, grads

    @torch.no_grad()
    def run(self, cfg: SamplerConfig, log: Callable | None = None) -> SamplerOutput:
        """log(step: int, t: int, m: int, batch, terms | None) is called after every update."""
        gen = torch.Generator().manual_seed(cfg.seed)
        sch, N = self.prior.scheduler, cfg.pairs
        D = self.prior.dim
        x = torch.randn(2 * N, D, generator=gen)  # PK rows 0..N-1, PL rows N..2N-1
        v_ho = sample_handover(self.ctx, N, gen)
        use_prior = cfg.proposals == "prior"
        steps = sch.timesteps
        if not use_prior:  # the antipodal grasps stand at t = k; the same handover samples
            x = self.antipodal_x(2 * N, cfg.seed)
            steps = [t for t in sch.timesteps if t <= cfg.k]
        M = 1 if cfg.mode == "nomcmc" else cfg.mcmc
        guided = cfg.mode != "noebm"
        smc = Particles(N, cfg.resample, gen) if cfg.resample is not None and guided else None
        self.particles = smc
        evals, step = 0, 0
        terms = None
        for t in steps:
            a, ab, sig = sch.alpha[t], sch.alpha_bar[t], sch.sigma[t]
            reps = M if (t <= cfg.k and guided) else 1
            for _m in range(reps):
                if use_prior:
                    eps = self.prior.eps(x, t, self.feats)
                    evals += 1
                    mu = (x - (1 - a) / math.sqrt(1 - ab) * eps) / math.sqrt(a)
                else:  # the prior's term off: the energies' gradient step alone
                    mu = x
                if guided and cfg.k < t <= cfg.guide_from:
                    # guidance through the clean-sample prediction of an earlier step
                    x0 = (x - math.sqrt(1 - ab) * eps) / math.sqrt(ab)
                    with torch.enable_grad():
                        terms, (g_pk, g_pl, g_ho) = self.energies(x0[:N], x0[N:], v_ho, cfg)
                    mu = mu - _cap(torch.cat([g_pk, g_pl]), cfg.max_step)
                    v_ho = v_ho - _cap(g_ho, cfg.max_step)
                elif t <= cfg.k and guided:
                    with torch.enable_grad():
                        terms, (g_pk, g_pl, g_ho) = self.energies(mu[:N], mu[N:], v_ho, cfg)
                    g = torch.cat([g_pk, g_pl])
                    mu = mu - _cap(g, cfg.max_step)
                    v_ho = v_ho - _cap(g_ho, cfg.max_step)
                if smc is not None and terms is not None and t <= cfg.resample.start:
                    idx = smc.step(tuple_energy(terms))
                    if idx is not None:
                        mu = torch.cat([mu[:N][idx], mu[N:][idx]])
                        v_ho = v_ho[idx]
                if use_prior:
                    z = torch.randn(2 * N, D, generator=gen) if t > 1 else torch.zeros(2 * N, D)
                    x = mu + sig * z
                else:
                    x = mu
                step += 1
                if log is not None:
                    log(step, t, _m, self.tuples(x[:N], x[N:], v_ho), terms)
        b = self.tuples(x[:N], x[N:], v_ho)
        with torch.enable_grad():
            final = all_terms(self.ctx, b, cfg.params, self.ik)
        final = {k: v.detach() for k, v in final.items()}
        return SamplerOutput(b.G_pk, b.G_pl, b.ho, b, final, evals)
