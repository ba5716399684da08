"""Shortcutting and smoothing of planner paths, jerk-limited timing, the sphere pre-check."""

import numpy as np
import pytest

from planner.motion.collision import CellChecker
from planner.motion.paths import interpolate, path_length, plan_path, segment_free, shortcut
from planner.motion.precheck import SpherePrecheck
from planner.motion.timing import (
    jerk_ratio,
    optimal_duration,
    sample_ratios,
    time_jerk,
    time_path,
    time_stops,
)
from twin.cell import UR12E_VMAX
from twin.scene import build_scene

V = 0.95 * UR12E_VMAX
A = np.array([2.5, 2.5, 3.0, 4.0, 4.0, 4.0])
J = np.array([25.0, 25.0, 30.0, 40.0, 40.0, 40.0])


def _wall(q):
    """A wall in joint space: joints 0 and 1 may not both be near zero."""
    return not (abs(q[0]) < 0.3 and abs(q[1]) < 1.0)


def _seg(a, b):
    return segment_free(_wall, a, b, 0.01)


def _every_sample_free(tr):
    return all(_wall(q) for q in tr.q)


def test_a_needless_detour_gets_shorter_and_stays_free_at_every_sample():
    a, b = np.array([-1.0, 0, 0, 0, 0, 0]), np.array([1.0, 0, 0, 0, 0, 0])
    # around the wall, then a pointless excursion of joints 2-4 and far past the wall's end
    W = np.array([a, [-1.0, 1.5, 0.8, 0.5, 0, 0], [0.0, 2.5, 1.5, -0.7, 0.4, 0],
                  [1.0, 1.5, 0.2, 0, 0, 0], b])  # fmt: skip
    assert all(_seg(p, q) for p, q in zip(W[:-1], W[1:], strict=True))
    S = shortcut(W, _seg, iters=60, seed=0)
    np.testing.assert_allclose(S[[0, -1]], [a, b])
    assert path_length(S) < 0.8 * path_length(W), (path_length(S), path_length(W))
    assert all(_seg(p, q) for p, q in zip(S[:-1], S[1:], strict=True))
    # timed: stopping at the corners follows the checked polyline exactly; the smoothed
    # spline is kept only where every 2 ms sample is free (the planner re-checks the same)
    stops = time_stops(S, V, A, J)
    assert _every_sample_free(stops)
    assert path_length(stops.q) <= path_length(S) + 1e-6
    smooth = time_jerk(S, V, A, J)
    print(
        f"\ndetour {path_length(W):.2f} rad -> {path_length(S):.2f} rad, {len(S)} waypoints; "
        f"stops {stops.duration:.2f} s, smoothed {smooth.duration:.2f} s "
        f"({'free' if _every_sample_free(smooth) else 'grazes: not used'})"
    )


def test_ompl_path_is_shortcut_near_the_detour_free_optimum():
    a, b = np.array([-1.0, 0, 0, 0, 0, 0]), np.array([1.0, 0, 0, 0, 0, 0])
    p = plan_path(_wall, a, b, "around the wall", timeout_s=2.0)
    assert p.planner == "rrtconnect"
    assert all(_wall(q) for q in interpolate(p.waypoints, 0.01))
    # the shortest way around: over the wall's end at |q1| = 1 (L1 travel 2 + 2 x 1); the
    # raw RRTConnect path wanders in all six joints (typically 10-20 rad)
    assert path_length(p.waypoints) < 2.0 * 4.0, path_length(p.waypoints)


@pytest.mark.parametrize(
    "W",
    [
        np.array([[0.0] * 6, [2.5, -1.0, 1.2, 0.5, 2.0, 1.0]]),
        np.array([[0.0] * 6, [0.5, -0.3, 0.4, 0.2, 0.1, 0], [1.0, 0.2, -0.3, 0.5, 0.3, 1]]),
        np.linspace([0.0] * 6, [0.1, 0.2, 0.3, 0, 0, 0], 21)
        + 0.01 * np.sin(np.linspace(0, 3, 21))[:, None],
        np.array([[0.0] * 6, [1e-3, 0, 0, 0, 0, 0]]),
    ],
    ids=["straight", "three waypoints", "dense curved", "tiny"],
)
def test_no_sample_exceeds_the_jerk_bound(W):
    tr = time_jerk(W, V, A, J)
    rv, ra, rj = sample_ratios(tr, V, A, J)
    assert rv <= 1.0 + 1e-9 and ra <= 1.0 + 1e-9 and rj <= 1.0 + 1e-6, (rv, ra, rj)
    np.testing.assert_allclose(tr.q[[0, -1]], W[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(np.diff(tr.t), 0.002, atol=1e-12)  # whole periods, last too
    assert np.all(tr.qd[[0, -1]] == 0)
    if len(W) == 2:  # the straight line: every joint on one normalised profile
        s = (tr.q - W[0]) / (W[1] - W[0] + 1e-300)
        assert np.ptp(s[:, np.abs(W[1] - W[0]) > 0], axis=1).max() < 1e-6
        assert rj <= 1.0 + 1e-6
        # jerk-limited costs little over the time-optimal (acceleration-limited) profile
        # on a move of some length (a 1 mrad move is all ramps)
        if np.abs(W[1] - W[0]).max() > 0.5:
            assert tr.duration <= 1.2 * time_path(W, V, A).duration
    # the bound is real: a lower one is respected too, and makes the move slower
    slow = time_jerk(W, V, A, J / 4)
    assert jerk_ratio(slow.q, 0.002, J / 4) <= 1.0 + 1e-6
    assert slow.duration >= tr.duration


def test_optimal_duration_of_a_stopping_polyline_is_piecewise():
    W = np.array([[0.0] * 6, [1.0, 0, 0, 0, 0, 0], [1.0, 1.0, 0, 0, 0, 0]])
    tr = time_stops(W, V, A, J)
    ref = optimal_duration(tr.q, V, A)
    piecewise = sum(time_path(W[i : i + 2], V, A).duration for i in range(2))
    assert abs(ref - piecewise) < 1e-6
    assert ref < tr.duration < 1.2 * ref


@pytest.fixture(scope="module")
def precheck():
    scene = build_scene("t_brick")
    ch = CellChecker(scene)
    home = {a: scene.cell.home(a) for a in ("left", "right")}
    ch.set_state(home, width={"left": 0.14, "right": 0.14})
    pre = SpherePrecheck(ch)
    pre.context()
    return ch, pre, home


def test_sphere_centres_follow_the_model(precheck):
    ch, pre, home = precheck
    Q = np.random.default_rng(0).uniform(-np.pi, np.pi, (5, 6))
    C = pre._centres("left", Q)
    A_ = pre.arms["left"]
    for q, c in zip(Q, C, strict=True):
        ch.set_state({"left": q, "right": home["right"]})
        ref = np.array(
            [ch.d.xpos[b] + ch.d.xmat[b].reshape(3, 3) @ cb
             for b, cb in zip(A_["body"], A_["c_body"], strict=True)]
        )  # fmt: skip
        # the sphere centres ride on the body frames MuJoCo computes
        ch.set_state(home)
        np.testing.assert_allclose(c, ref, atol=1e-9)


def test_sphere_precheck_rejects_real_collisions_only(precheck):
    ch, pre, home = precheck
    down = np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0])  # upper arm tilted into the table
    rej = pre.rejects({"left": np.stack([home["left"], down]), "right": home["right"]})
    assert rej.tolist() == [False, True]
    rng = np.random.default_rng(1)
    Q = rng.uniform(-np.pi, np.pi, (300, 6))
    Q[:, 1] = rng.uniform(-np.pi, 0.0, 300)  # upper arm above the table's plane mostly
    rej = pre.rejects({"left": Q, "right": home["right"]})
    exact = []
    for q in Q:
        ch.set_state({"left": q, "right": home["right"]})
        exact.append(ch.collides())
    exact = np.array(exact)
    assert rej.any() and exact[rej].mean() > 0.9  # what it rejects, the exact check counts
    assert not (rej & ~exact & ~_below_table_top(pre, Q)).any()


def _below_table_top(pre, Q):
    """States with a sphere centre below the table top (a link through the slab: MuJoCo's
    capsule-box test can miss a capsule that passes through a thin box)."""
    return (pre._centres("left", Q)[..., 2] < 0.0).any(1)
