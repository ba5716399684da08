"""Free-space joint paths: a straight move when a dense check passes, else OMPL RRTConnect.

The validity checker is the exact MuJoCo check of the whole cell (`CellChecker`): the other
arm at its current state and a held object attached to its gripper.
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
    planner: str  #: "straight" or "rrtconnect"
    plan_time_s: float


def interpolate(W: np.ndarray, resolution: float) -> np.ndarray:
    """Densify a polyline so consecutive points differ by <= resolution [rad] (inf-norm)."""
    out = [W[0]]
    for a, b in zip(W[:-1], W[1:], strict=True):
        n = max(1, int(np.ceil(np.abs(b - a).max() / resolution)))
        s = np.linspace(0, 1, n + 1)[1:, None]
        out.extend(a + s * (b - a))
    return np.asarray(out)


def segment_free(valid: Callable[[np.ndarray], bool], a, b, resolution: float = 0.01) -> bool:
    """Dense check of the straight joint segment a -> b (endpoints included)."""
    return all(valid(q) for q in interpolate(np.array([a, b]), resolution))


def plan_path(
    valid: Callable[[np.ndarray], bool],
    q_start: np.ndarray,
    q_goal: np.ndarray,
    name: str,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    timeout_s: float = 2.0,
    resolution: float = 0.01,
    allow_straight: bool = True,
) -> JointPath:
    """A collision-free joint path q_start -> q_goal (n-dof, n = 6 or 12).

    `valid(q) -> bool` checks one configuration. Raises PathError naming `name`.
    """
    t0 = time.perf_counter()
    q_start, q_goal = np.asarray(q_start, float), np.asarray(q_goal, float)
    n = len(q_start)
    if not valid(q_start):
        raise PathError(f"segment '{name}': start configuration is in collision")
    if not valid(q_goal):
        raise PathError(f"segment '{name}': goal configuration is in collision")
    if allow_straight and segment_free(valid, q_start, q_goal, resolution):
        return JointPath(np.array([q_start, q_goal]), "straight", time.perf_counter() - t0)
    reps = n // 6
    lower = np.tile(UR12E_Q_MIN, reps) if lower is None else lower
    upper = np.tile(UR12E_Q_MAX, reps) if upper is None else upper
    # search near the straight line: a box around start and goal (keeps paths short)
    lo = np.maximum(lower, np.minimum(q_start, q_goal) - np.pi / 2)
    hi = np.minimum(upper, np.maximum(q_start, q_goal) + np.pi / 2)
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i in range(n):
        bounds.setLow(i, float(lo[i]))
        bounds.setHigh(i, float(hi[i]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(lambda s: bool(valid(np.array([s[i] for i in range(n)]))))
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(resolution / max(1e-9, float(np.max(hi - lo))))
    start, goal = space.allocState(), space.allocState()
    for i in range(n):
        start[i], goal[i] = float(q_start[i]), float(q_goal[i])
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(og.RRTConnect(si))

    def states(path):
        W = np.array([[st[i] for i in range(n)] for st in path.getStates()])
        W[0], W[-1] = q_start, q_goal
        return W

    def dense_ok(W):
        return all(
            segment_free(valid, a, b, resolution) for a, b in zip(W[:-1], W[1:], strict=True)
        )

    for _attempt in range(3):
        ss.clear()
        ss.solve(timeout_s)
        if not ss.haveExactSolutionPath():
            continue
        raw = states(ss.getSolutionPath())
        ss.simplifySolution(min(1.0, timeout_s))
        # the simplifier may cut corners: keep only a path verified densely
        for W in (states(ss.getSolutionPath()), raw):
            if dense_ok(W):
                return JointPath(W, "rrtconnect", time.perf_counter() - t0)
    raise PathError(f"segment '{name}': OMPL RRTConnect found no path in {timeout_s:.1f} s")
