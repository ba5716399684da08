"""Calibration moves over Zenoh: joint setpoints streamed to the robot side, states logged.

One streamer: a `Streamer` streams through the executor's own stream
(`executor.stream.Stream`, what `executor.run.execute` uses for a plan): the same protocol
(docs/protocol.md) through executor.link.RobotLink, one setpoint per arm per 2 ms period
(P.PERIOD_S), paced by link.robot_side.Pacer (realtime robots, on the stream's injected
clock, inside link.robot_side.RealtimeMode) or by the robot's applied seq (the lockstep twin,
at most `cfg.window` ahead), with the executor's checks and the limits of one ExecConfig
(default `ExecConfig()`, the executor's own: a state older than 50 ms realtime or 2 s
lockstep, a tracking error over 0.05 rad, a robot in HOLD or FAULT or gone). A caller that
needs other limits passes its own ExecConfig. Every state of every arm is logged with its
robot time by a StateLog.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from executor.link import P, RobotLink
from executor.stream import Abort, ExecConfig, Stream, connect

DT = P.PERIOD_S  #: [s]


class StreamError(RuntimeError):
    """The robot side refused or stopped the stream (the message says which arm and why)."""


@dataclass(frozen=True)
class StateRow:
    t: float  #: [s] robot clock
    applied_seq: int
    session: int
    q: np.ndarray  #: (6,) [rad] measured
    qd: np.ndarray  #: (6,) [rad/s] measured


class StateLog:
    """Every state of each arm, from a subscriber of its own on the link's session."""

    def __init__(self, link: RobotLink, arms):
        self.rows: dict[str, list[StateRow]] = {a: [] for a in arms}
        self.bad = 0
        self._lock = threading.Lock()
        self._subs = [
            link.session.declare_subscriber(
                P.key(link.prefix, a, "state"), lambda smp, a=a: self._on(a, smp)
            )
            for a in arms
        ]

    def _on(self, arm: str, smp) -> None:
        try:
            s = P.decode_state(smp.payload.to_bytes())
        except P.ProtocolError:
            self.bad += 1
            return
        with self._lock:
            self.rows[arm].append(StateRow(s.t, s.applied_seq, s.session, s.q, s.qd))

    def count(self, arm: str) -> int:
        with self._lock:
            return len(self.rows[arm])

    def since(self, arm: str, i: int) -> list[StateRow]:
        with self._lock:
            return list(self.rows[arm][i:])

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def min_jerk(q0: np.ndarray, q1: np.ndarray, duration: float):
    """(t (K,), q (K, 6), qd (K, 6)) of a quintic rest-to-rest move sampled every DT."""
    n = max(1, int(np.ceil(duration / DT)))
    s = np.arange(1, n + 1) / n
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    dp = (30 * s**2 - 60 * s**3 + 30 * s**4) / (n * DT)
    dq = q1 - q0
    return s * n * DT, q0 + p[:, None] * dq, dp[:, None] * dq


class Streamer:
    """Calibration's moves on the executor's stream (executor.stream.Stream) to every arm of
    a link; its checks raise StreamError. Use as a context manager (sends END).

    cfg: the stream's limits (default ExecConfig(), the executor's). clock, sleep: the
    stream's clock (the link's arrival times and the realtime Pacer are on it) and the
    Pacer's sleep (None: time.sleep)."""

    def __init__(
        self, link: RobotLink, cfg: ExecConfig | None = None, clock=time.monotonic, sleep=None
    ):
        self.cfg = ExecConfig() if cfg is None else cfg
        try:
            lockstep = connect(link, self.cfg)
        except Abort as e:
            raise StreamError(str(e)) from None
        self.link, self.arms, self.lockstep = link, list(link.arms), lockstep
        self.vmax = {
            a: (L.info.limits.vmax if L.info else P.ur12e_limits().vmax)
            for a, L in link.arms.items()
        }
        link.declare_alive()
        #: the executor's stream: its q_cmd starts at each arm's measured q
        self.stream = Stream(link, self.cfg, lockstep, clock=clock, sleep=sleep)
        #: every setpoint sent per arm: (seq, robot t [s], q (6,), qd (6,))
        self.sent: dict[str, list[tuple[int, float, np.ndarray, np.ndarray]]] = {
            a: [] for a in self.arms
        }
        self.ended = False
        self.stream.__enter__()  # realtime: RealtimeMode, then the Pacer

    @property
    def q(self) -> dict[str, np.ndarray]:
        """{arm: (6,)} the last commanded q."""
        return self.stream.q_cmd

    @property
    def k(self) -> int:
        """The last sent seq."""
        return self.stream.k

    @property
    def t0(self) -> dict[str, float]:
        """{arm: robot time [s]} of seq 0."""
        return self.stream.t0_robot

    def __enter__(self) -> Streamer:
        return self

    def __exit__(self, *exc) -> None:
        self.end()

    # --- one period ---------------------------------------------------------------------
    def send(self, q: dict | None = None, qd: dict | None = None) -> None:
        """One setpoint per arm (arms not in q hold their last one, zero velocity)."""
        st = self.stream
        if q is not None:
            for a in self.arms:
                if a in q:
                    st.q_cmd[a] = np.asarray(q[a], float).copy()
        v = {a: np.asarray(qd[a], float) for a in self.arms if a in qd} if qd else None
        try:
            st.send(v)
        except Abort as e:
            raise StreamError(str(e)) from None
        for a in self.arms:
            vel = np.zeros(6) if v is None or a not in v else v[a].copy()
            self.sent[a].append((st.k, st.t0_robot[a] + st.k * DT, st.q_cmd[a].copy(), vel))

    # --- moves --------------------------------------------------------------------------
    def move(self, q_goal: dict, speed: float = 0.25, amax: float = 2.0) -> None:
        """Rest-to-rest quintic to q_goal {arm: (6,)} at <= speed * vmax and <= amax [rad/s^2]."""
        dur = 0.1
        for a, g in q_goal.items():
            dq = np.abs(np.asarray(g, float) - self.q[a])
            dur = max(dur, float(np.max(1.875 * dq / (speed * self.vmax[a]))))
            dur = max(dur, float(np.sqrt(5.78 * dq.max() / amax)))
        q0 = {a: self.q[a].copy() for a in q_goal}
        traj = {a: min_jerk(q0[a], np.asarray(g, float), dur) for a, g in q_goal.items()}
        n = len(next(iter(traj.values()))[0])
        for i in range(n):
            q = {a: tr[1][i] for a, tr in traj.items()}
            self.send(q, {a: tr[2][i] for a, tr in traj.items()})
        self.stream.collect_young()  # realtime: between moves, as the executor between phases

    def hold(self, seconds: float) -> None:
        for _ in range(int(round(seconds / DT))):
            self.send()

    def end(self) -> None:
        """The last setpoint (END, the executor's final hold): the robots hold where they
        are; leaves realtime mode; idempotent."""
        if self.ended:
            return
        self.ended = True
        self.stream.__exit__(None, None, None)
