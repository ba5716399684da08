"""Free-space joint paths: a straight move when a dense check passes, else OMPL RRTConnect
followed by shortcutting (every shortcut checked densely).

The validity checker is the exact MuJoCo check of the whole cell (`CellChecker`): the other
arm at its current state and a held object attached to its gripper. Dense checks of whole
segments go through `valid_many(Q) -> bool` when given (the batched sphere pre-check in
front of the exact check), else state by state.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from twin.cell import UR12E_Q_MAX, UR12E_Q_MIN

ou.setLogLevel(ou.LOG_WARN)
# OMPL accepts a seed only before its first random number: fix it once, per process
ou.RNG.setSeed(1)


class PathError(RuntimeError):
    """No collision-free path; str() names the segment and the reason."""


@dataclass(frozen=True)
class JointPath:
    waypoints: np.ndarray  #: (N, n) [rad], first = start, last = goal
    planner: str  #: "straight", "rrtconnect" or "bkpiece1"
    plan_time_s: float
    checks: int = 0  #: states the planner checked


def interpolate(W: np.ndarray, resolution: float) -> np.ndarray:
    """Densify a polyline so consecutive points differ by <= resolution [rad] (inf-norm)."""
    out = [W[0]]
    for a, b in zip(W[:-1], W[1:], strict=True):
        n = max(1, int(np.ceil(np.abs(b - a).max() / resolution)))
        s = np.linspace(0, 1, n + 1)[1:, None]
        out.extend(a + s * (b - a))
    return np.asarray(out)


def segment_free(
    valid: Callable[[np.ndarray], bool], a, b, resolution: float = 0.01, valid_many=None
) -> bool:
    """Dense check of the straight joint segment a -> b (endpoints included)."""
    Q = interpolate(np.array([a, b]), resolution)
    if valid_many is not None:
        return bool(valid_many(Q))
    return all(valid(q) for q in Q)


def path_length(W: np.ndarray) -> float:
    """Joint travel [rad] of a polyline: the sum over segments of the L1 joint change."""
    return float(np.abs(np.diff(W, axis=0)).sum())


def shortcut(
    W: np.ndarray,
    seg_free: Callable[[np.ndarray, np.ndarray], bool],
    iters: int = 60,
    seed: int = 0,
) -> np.ndarray:
    """A shorter polyline from W with the same ends, every new segment checked by
    seg_free(a, b): first greedily (from each kept waypoint, the farthest one it sees), then
    random shortcuts between two points anywhere on the path, half of them partial (one
    joint made linear over the stretch, the others as they were: removes a joint's
    needless wandering where the full shortcut is blocked). Deterministic in `seed`."""
    P = _greedy(np.asarray(W, float), seg_free)
    rng = np.random.default_rng(seed)
    for _ in range(iters):
        if len(P) < 3:
            break
        seg = np.abs(np.diff(P, axis=0)).sum(1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        u, v = np.sort(rng.uniform(0, cum[-1], 2))
        i, j = np.searchsorted(cum, [u, v], side="right") - 1
        i, j = min(i, len(P) - 2), min(j, len(P) - 2)
        if i == j:
            continue

        fu, fv = (u - cum[i]) / max(seg[i], 1e-12), (v - cum[j]) / max(seg[j], 1e-12)
        a, b = P[i] + fu * (P[i + 1] - P[i]), P[j] + fv * (P[j + 1] - P[j])
        if rng.uniform() < 0.5:  # partial shortcut: one joint straightened, the rest follow
            k = int(rng.integers(P.shape[1]))
            sub = np.vstack([a, P[i + 1 : j + 1], b])
            w = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(sub, axis=0)).sum(1))])
            new = sub.copy()
            new[:, k] = a[k] + (b[k] - a[k]) * w / max(w[-1], 1e-12)
            if path_length(new) >= path_length(sub) - 1e-6:
                continue
            if all(seg_free(x, y) for x, y in zip(new[:-1], new[1:], strict=True)):
                P = np.vstack([P[: i + 1], new, P[j + 1 :]])
            continue
        if path_length(np.array([a, b])) >= path_length(np.vstack([a, P[i + 1 : j + 1], b])) - 1e-6:
            continue
        if seg_free(a, b):
            P = np.vstack([P[: i + 1], a, b, P[j + 1 :]])
    from planner.motion.timing import dedupe

    return _greedy(dedupe(P), seg_free)  # drop the corners the partial shortcuts made needless


def _greedy(W: np.ndarray, seg_free) -> np.ndarray:
    """From each kept waypoint, on to the farthest later one it reaches straight."""
    out, i = [W[0]], 0
    while i < len(W) - 1:
        for j in range(len(W) - 1, i, -1):
            if j == i + 1 or seg_free(W[i], W[j]):
                out.append(W[j])
                i = j
                break
    return np.asarray(out)


def plan_path(
    valid: Callable[[np.ndarray], bool],
    q_start: np.ndarray,
    q_goal: np.ndarray,
    name: str,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    timeout_s: float = 10.0,
    resolution: float = 0.01,
    allow_straight: bool = True,
    valid_many: Callable[[np.ndarray], bool] | None = None,
    shortcut_iters: int = 60,
    seg_free: Callable[[np.ndarray, np.ndarray], bool] | None = None,
    check_budget: int = 20000,
    attempts: int = 4,
) -> JointPath:
    """A collision-free joint path q_start -> q_goal (n-dof, n = 6 or 12).

    `valid(q) -> bool` checks one configuration; `valid_many(Q) -> bool` (optional) checks a
    batch (all free). `seg_free(a, b) -> bool` (optional) replaces the dense check of a
    straight segment at `resolution` (the caller's check of exactly the states a timed
    segment visits). Each OMPL query stops after `check_budget` validity checks (so the
    result does not depend on the machine's load); up to `attempts` queries (RRTConnect near
    the straight line twice, over the joint range, BKPIECE1 over the joint range) within
    `timeout_s` in all (a safety net). Raises PathError naming `name`.
    """
    t0 = time.perf_counter()
    q_start, q_goal = np.asarray(q_start, float), np.asarray(q_goal, float)
    n = len(q_start)
    if not valid(q_start):
        raise PathError(f"segment '{name}': start configuration is in collision")
    if not valid(q_goal):
        raise PathError(f"segment '{name}': goal configuration is in collision")

    def seg_ok(a, b):
        if seg_free is not None:
            return bool(seg_free(a, b))
        return segment_free(valid, a, b, resolution, valid_many)

    if allow_straight and seg_ok(q_start, q_goal):
        return JointPath(np.array([q_start, q_goal]), "straight", time.perf_counter() - t0)
    reps = n // 6
    lower = np.tile(UR12E_Q_MIN, reps) if lower is None else lower
    upper = np.tile(UR12E_Q_MAX, reps) if upper is None else upper
    # search near the straight line first (a box around start and goal keeps paths short),
    # then the whole joint range; RRTConnect, then BKPIECE1 (a different exploration)
    near = (
        np.maximum(lower, np.minimum(q_start, q_goal) - np.pi / 2),
        np.minimum(upper, np.maximum(q_start, q_goal) + np.pi / 2),
    )
    tries = [(og.RRTConnect, near), (og.RRTConnect, near), (og.RRTConnect, (lower, upper)),
             (og.BKPIECE1, (lower, upper))][:max(1, attempts)]  # fmt: skip
    used = 0
    for k, (alloc, (lo, hi)) in enumerate(tries):
        if k and time.perf_counter() - t0 > timeout_s:
            break
        raw, n_checks = _solve(valid, q_start, q_goal, lo, hi, alloc, resolution,
                               check_budget, t0 + timeout_s)  # fmt: skip
        used += n_checks
        if raw is None:
            continue
        # the planner's motions are checked at its resolution only at states; a path is kept
        # only when every segment passes the dense check (shortcuts are checked as added)
        if not all(seg_ok(a, b) for a, b in zip(raw[:-1], raw[1:], strict=True)):
            continue
        W = shortcut(raw, seg_ok, shortcut_iters, seed=k)
        return JointPath(W, alloc.__name__.lower(), time.perf_counter() - t0, used)
    raise PathError(
        f"segment '{name}': OMPL found no path ({len(tries)} tries of {check_budget} states "
        f"each: RRTConnect near the straight line, over the joint range, BKPIECE1; "
        f"{used} states checked, {time.perf_counter() - t0:.1f} s)"
    )


def _solve(valid, q_start, q_goal, lo, hi, alloc, resolution, budget, deadline):
    """One OMPL query: (raw waypoints (N, n) or None, states checked). It stops after
    `budget` validity checks (the planner's work, independent of the machine's load) or at
    the wall-clock `deadline` (perf_counter), whichever comes first."""
    n = len(q_start)
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i in range(n):
        bounds.setLow(i, float(lo[i]))
        bounds.setHigh(i, float(hi[i]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    count = [0]

    def is_valid(s):
        count[0] += 1
        return bool(valid(np.array(s[0:n])))

    ss.setStateValidityChecker(is_valid)
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(resolution / max(1e-9, float(np.max(hi - lo))))
    start, goal = space.allocState(), space.allocState()
    for i in range(n):
        start[i], goal[i] = float(q_start[i]), float(q_goal[i])
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(alloc(si))
    ptc = ob.PlannerTerminationCondition(
        lambda: count[0] >= budget or time.perf_counter() > deadline
    )
    ss.solve(ptc)
    if not ss.haveExactSolutionPath():
        return None, count[0]
    W = np.array([[st[i] for i in range(n)] for st in ss.getSolutionPath().getStates()])
    W[0], W[-1] = q_start, q_goal
    return W, count[0]
