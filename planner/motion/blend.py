"""Blended sequences (`MotionConfig.blend`, on in `MotionConfig.fast()`): no stop where none
is needed.

The segments (planner.motion.segments) are each timed rest to rest. After the sequence is
planned, consecutive motion phases with no gripper action between them (home -> pre-pick
and the pick approach; the lift, the move to the handover and the regrasp approach; the
retreat and the way home) are merged, greedily, front to back, into one phase:

- each arm's straight joint segments in the group are timed as one jerk-limited trajectory
  through their end points (`timing.time_chain`: one ruckig profile per segment, passing
  each inner waypoint at a velocity and zero acceleration), at rest only at the group's
  ends, i.e. at the grips and releases (and at the plan's start and end);
- at a corner into an approach (or out of a lift or retreat) the velocity points along that
  straight segment, so it stays the straight joint line it was checked as; between two free
  moves it points along the bisector of the two directions (a corner sharper than ~80 deg:
  a stop). Its size is a share (`BLEND_SHARES`) of the smaller of the two segments' peak
  speeds; an approach, lift or retreat keeps its own peak joint speeds (its tool speed);
- an arm that only moves in a later phase of the group starts with the group (earlier than
  before: the two arms overlap more);
- a phase whose path is not one straight joint segment (a planned path, a tracked line)
  ends a group: it keeps its own timing.

A merged phase is accepted only when it is shorter than the phases it replaces and every one
of its 2 ms samples passes what the segments' samples passed: the exact collision check in
the phase's context (`CellChecker.arm_free_fn`, the other arm where it is, the grippers'
openings, the object held or resting), every joint within its range and its speed,
acceleration and jerk limits (finite differences of the samples, `timing.sample_ratios`),
and the tool of an approach, lift or retreat within `line_tolerance` of its line (or no
farther off it than before). Otherwise the next smaller share is tried, and then the
group ends there: the phases keep their rest-to-rest timing (the stop-at-corners timing).
"""

from __future__ import annotations

import numpy as np

from planner.motion.timing import TimingError, Trajectory, sample_ratios, time_chain
from planner.plan import SAMPLE_DT, Phase
from twin.cell import UR12E_Q_MAX, UR12E_Q_MIN

#: the corner speed as a share of the smaller neighbouring segment's peak speed, tried in turn
BLEND_SHARES = (1.0, 0.8, 0.5, 0.25)
#: kinds whose segment keeps its straight line through a blend (the corner velocity along it)
LINE_KINDS = ("approach", "lift", "retreat")
#: kinds during which the other arm keeps still (what the tool moves in on or backs off from)
CONTACT_KINDS = ("approach", "retreat")
#: [rad] a phase's samples within this of their chord count as one straight joint segment
STRAIGHT_TOL = 1e-6


def _straight(Q: np.ndarray) -> bool:
    d = Q[-1] - Q[0]
    dd = float(d @ d)
    if dd < 1e-18:
        return False
    lam = (Q - Q[0]) @ d / dd
    return float(np.abs(Q - Q[0] - lam[:, None] * d).max()) <= STRAIGHT_TOL


class _Seg:
    """One arm's straight joint segment a -> b in one phase (a planned path's phase: one of
    its pieces between waypoints)."""

    def __init__(self, ph: Phase, arm: str, a=None, b=None):
        Q = ph.q[arm]
        self.a = Q[0].copy() if a is None else np.asarray(a, float)
        self.b = Q[-1].copy() if b is None else np.asarray(b, float)
        self.kind, self.phase, self.Q = ph.kind, ph, Q
        self.line = ph.kind in LINE_KINDS and a is None
        self.peak = np.abs(ph.qd[arm]).max(0)  #: (6,) peak joint speeds of its own timing
        self.speed = float(np.linalg.norm(ph.qd[arm], axis=1).max())
        d = self.b - self.a
        self.u = d / max(float(np.linalg.norm(d)), 1e-12)


def _segments(ph: Phase, arm: str, ways: dict) -> list[_Seg] | None:
    """arm's straight segments in ph: one when its samples are straight, a planned path's
    pieces between its waypoints (whose timed samples were checked, not these: the blend's
    samples are checked anew), else None."""
    if _straight(ph.q[arm]):
        return [_Seg(ph, arm)]
    W = ways.get(arm)
    if W is None or len(W) < 2 or ph.kind in LINE_KINDS:
        return None
    if not (np.allclose(W[0], ph.q[arm][0]) and np.allclose(W[-1], ph.q[arm][-1])):
        return None
    return [_Seg(ph, arm, W[i], W[i + 1]) for i in range(len(W) - 1)]


def _moves(ph: Phase, arm: str) -> bool:
    return arm in ph.arms and float(np.abs(ph.q[arm] - ph.q[arm][0]).max()) > 1e-12


def joints_ok(t, Q: np.ndarray, QD: np.ndarray, vmax, amax, jmax) -> bool:
    """Every sample of Q (T, 6) (speeds QD) within the joint range and the speed,
    acceleration and jerk limits (those two from finite differences, timing.sample_ratios)."""
    rv, ra, rj = sample_ratios(Trajectory(np.asarray(t, float), Q, QD, Q), vmax, amax, jmax)
    if rv > 1 + 1e-9 or ra > 1 + 1e-6 or rj > 1 + 1e-6:
        return False
    return not (np.any(Q < UR12E_Q_MIN) or np.any(Q > UR12E_Q_MAX))


class Blender:
    """Merges a Segments planner's phases (seg.phases, from q_start) where that is free."""

    def __init__(self, seg, q_start: dict):
        self.seg, self.q_start = seg, {a: np.asarray(q, float) for a, q in q_start.items()}
        self.vmax, self.amax, self.jmax = seg.vmax, seg.amax, seg.jmax
        self.blends: list[dict] = []  #: what was merged: names, before / after [s]
        self.refused: list[str] = []  #: groups not merged, and why (diagnostics)

    # --- one arm's chain -------------------------------------------------------------------
    def _corner(self, s0: _Seg, s1: _Seg, share: float) -> np.ndarray:
        if s0.line and s1.line:
            return np.zeros(6)  # two lines: a stop
        if s1.line:
            d = s1.u
        elif s0.line:
            d = s0.u
        else:
            if float(s0.u @ s1.u) < 0.2:
                return np.zeros(6)  # a corner sharper than ~80 deg: a stop
            d = s0.u + s1.u
            d = d / np.linalg.norm(d)
        sigma = share * min(s0.speed, s1.speed)
        caps = np.minimum(self._cap(s0), self._cap(s1))
        big = np.abs(d) > 1e-12
        if big.any():
            sigma = min(sigma, float(np.min(caps[big] / np.abs(d[big]))) * 0.999)
        return sigma * d

    def _cap(self, s: _Seg) -> np.ndarray:
        return np.maximum(s.peak, 1e-3) if s.line else self.vmax

    def _chain(self, arm: str, segs: list[_Seg], share: float):
        W = np.vstack([segs[0].a] + [s.b for s in segs])
        V = np.zeros_like(W)
        for i in range(1, len(segs)):
            V[i] = self._corner(segs[i - 1], segs[i], share)
        tr, at = time_chain(W, V, [self._cap(s) for s in segs], self.amax, self.jmax,
                            lines=[s.line for s in segs])  # fmt: skip
        rv, ra, rj = sample_ratios(tr, self.vmax, self.amax, self.jmax)
        if rv > 1 + 1e-9 or ra > 1 + 1e-6 or rj > 1 + 1e-6:
            self.why = f"samples over the limits (v {rv:.3f}, a {ra:.3f}, j {rj:.3f})"
            return None
        if np.any(tr.q < UR12E_Q_MIN) or np.any(tr.q > UR12E_Q_MAX):
            self.why = "out of the joint range"
            return None
        for i, s in enumerate(segs):  # an approach, lift or retreat stays on its line
            if s.line and not self._on_line(arm, s, tr.q[at[i] : at[i + 1] + 1]):
                self.why = f"the {s.kind} leaves its line"
                return None
        return tr, at

    def _on_line(self, arm: str, s: _Seg, Q: np.ndarray) -> bool:
        seg = self.seg
        _, T = seg._tcp(arm, np.vstack([s.a, s.b]))
        sub = lambda X: X[np.unique(np.linspace(0, len(X) - 1, 60).astype(int))]  # noqa: E731
        before = seg._line_dev(arm, sub(s.Q), T[0], T[1])
        after = seg._line_dev(arm, sub(Q), T[0], T[1])
        return after <= max(seg.cfg.line_tolerance, before + 1e-4)

    # --- a group of phases -----------------------------------------------------------------
    def _merge(self, group: list[Phase], q0: dict, ctx: dict, ways: dict):
        """The merged phase of group (consecutive motion phases), or None."""
        arms = [a for a in q0 if any(_moves(ph, a) for ph in group)]
        names = " + ".join(ph.name for ph in group)
        if not arms or len(arms) > 2:
            return None
        segs = {}
        for a in arms:
            phs = [ph for ph in group if _moves(ph, a)]
            if len(phs) == 1:
                segs[a] = [_Seg(phs[0], a)]  # kept as timed (single, see below)
                continue
            parts = [_segments(ph, a, ways.get(id(ph), {})) for ph in phs]
            if any(p is None for p in parts):
                self.refused.append(f"{names}: not straight joint segments")
                return None
            segs[a] = [sg for p in parts for sg in p]
        before = sum(ph.duration for ph in group)
        why, cands = "no corner speed within the limits", []
        for share in BLEND_SHARES:
            trs, quiet = {}, {}
            for a in arms:
                if len([ph for ph in group if _moves(ph, a)]) == 1:  # its own timing
                    ph = segs[a][0].phase
                    trs[a] = (ph.q[a], ph.qd[a])
                    quiet[a] = [(0, len(ph.t) - 1)] if ph.kind in CONTACT_KINDS else []
                    continue
                try:
                    out = self._chain(a, segs[a], share)
                except TimingError as e:
                    why, out = str(e), None
                if out is None:
                    why = getattr(self, "why", why)
                    break
                tr, at = out
                trs[a] = (tr.q, tr.qd)
                quiet[a] = [(int(at[i]), int(at[i + 1])) for i, sg in enumerate(segs[a])
                            if sg.kind in CONTACT_KINDS]  # fmt: skip
            else:
                trs = self._apart(trs, quiet)
                if trs is None:
                    why = "the other arm moves during an approach or retreat"
                    continue
                cands.append((max(len(q) for q, _ in trs.values()), share, trs))
        if not cands:
            self.refused.append(f"{names}: {why}")
            return None
        cands.sort(key=lambda c: (c[0], -c[1]))  # the shortest first
        if (cands[0][0] - 1) * SAMPLE_DT >= before - 1e-9:
            self.refused.append(f"{names}: not shorter")
            return None
        for n, _, trs in cands:
            if (n - 1) * SAMPLE_DT >= before - 1e-9:
                break
            ph = self._phase(group, trs, n)
            if self._free(ph, q0, ctx):
                self.seg._contexts[id(ph)] = (ph, ctx, {})  # checked in (planner.motion.held)
                return ph
        self.refused.append(f"{names}: collides")
        return None

    @staticmethod
    def _apart(trs: dict, quiet: dict) -> dict | None:
        """Two arms' samples (from the group's start) with one arm's start delayed (held
        where it is) so that the other arm is at rest during each approach and retreat: the
        target an approach moves in on, and the object a retreat backs away from, keep
        still, as when the segments ran one after the other. None: no such delay."""
        if len(trs) < 2:
            return trs
        arms = list(trs)
        moving = {}
        for a, (q, _) in trs.items():
            idx = np.flatnonzero(np.abs(np.diff(q, axis=0)).max(1) > 1e-12)
            moving[a] = (int(idx[0]), int(idx[-1]) + 1) if len(idx) else None
        off = dict.fromkeys(arms, 0)
        for _ in range(3):
            for x in arms:
                y = next(b for b in arms if b != x)
                if moving[y] is None:
                    continue
                end_x = len(trs[x][0]) - 1
                for s, e in quiet[x]:
                    y0, y1 = moving[y][0] + off[y], moving[y][1] + off[y]
                    if s + off[x] >= y1 or e + off[x] <= y0:
                        continue
                    if e == end_x:  # an approach at x's end: x starts later
                        off[x] = y1 - s
                    elif s == 0:  # a retreat at x's start: y starts later
                        off[y] = e + off[x] - moving[y][0]
        for x in arms:  # every window clear now?
            y = next(b for b in arms if b != x)
            if moving[y] is None:
                continue
            y0, y1 = moving[y][0] + off[y], moving[y][1] + off[y]
            if any(not (s + off[x] >= y1 or e + off[x] <= y0) for s, e in quiet[x]):
                return None
        out = {}
        for a, (q, qd) in trs.items():
            k = off[a]
            out[a] = (np.vstack([np.repeat(q[:1], k, 0), q]),
                      np.vstack([np.zeros((k, q.shape[1])), qd]))  # fmt: skip
        return out

    def _phase(self, group, trs, n) -> Phase:
        kind = "approach" if group[-1].kind == "approach" else "move"
        name = " + ".join(ph.name for ph in group)
        ph = Phase(name=name, kind=kind, arms=tuple(trs), t=np.arange(n) * SAMPLE_DT)
        for a, (q, qd) in trs.items():
            pad = n - len(q)
            ph.q[a] = np.vstack([q, np.repeat(q[-1:], pad, 0)])
            ph.qd[a] = np.vstack([qd, np.zeros((pad, 6))])
        return ph

    def _free(self, ph: Phase, q0: dict, ctx: dict) -> bool:
        from planner.motion.segments import coarse_first

        ch, arms = self.seg.checker, ph.arms
        free = ch.arm_free_fn(arms if len(arms) > 1 else arms[0], dict(q0), **ctx)
        Qs = [ph.q[a] for a in arms]
        return all(free(*(Q[i] for Q in Qs)) for i in coarse_first(len(ph.t)))

    # --- the plan --------------------------------------------------------------------------
    def run(self, phases: list[Phase], contexts: dict) -> list[Phase]:
        """The phases with each run of mergeable motion phases merged. contexts: id(phase)
        -> (phase, its check context: width, held, T_world_object), as the segments were
        checked in (a phase without one is left alone)."""
        q = dict(self.q_start)
        out: list[Phase] = []
        i = 0
        while i < len(phases):
            ph = phases[i]
            if not ph.is_motion or contexts.get(id(ph), (None,))[0] is not ph:
                out.append(ph)
                i += 1
                continue
            ctx, q0 = contexts[id(ph)][1], dict(q)
            ways = {id(p): contexts[id(p)][2] for p in phases
                    if contexts.get(id(p), (None,))[0] is p}  # fmt: skip
            group, merged = [ph], None
            j = i + 1
            while (j < len(phases) and phases[j].is_motion
                   and contexts.get(id(phases[j]), (None,))[0] is phases[j]):  # fmt: skip
                m = self._merge(group + [phases[j]], q0, ctx, ways)
                if m is None:
                    break
                group, merged = group + [phases[j]], m
                j += 1
            if merged is not None:
                self.blends.append({"phases": [g.name for g in group],
                                    "before_s": sum(g.duration for g in group),
                                    "after_s": merged.duration})  # fmt: skip
                out.append(merged)
            else:
                out.extend(group)
            for g in group:
                for a in g.arms:
                    q[a] = g.q[a][-1].copy()
            i = j if merged is not None else i + 1
        return out
