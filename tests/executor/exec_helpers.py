"""Helpers for the execution-layer tests: free ports, the twin server as a subprocess, a
bare protocol client."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from executor.procs import free_port, stop_process

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent


class TwinProcess:
    """`python -m twin serve` as a child process on a fresh loopback port."""

    def __init__(self, task="cup", lockstep=True, extra=()):
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        cmd = [sys.executable, "-m", "twin", "serve", task, "--listen", self.endpoint]
        cmd += ["--lockstep"] if lockstep else ["--realtime"]
        cmd += list(extra)
        env = dict(os.environ, MUJOCO_GL="egl", PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        line = self.proc.stdout.readline()  # "twin serving ..." once the session is open
        if "twin serving" not in line:
            self.stop()
            raise RuntimeError(f"twin server did not start: {line!r}")

    def kill(self) -> float:
        """SIGKILL; returns time.time() just before the signal."""
        t = time.time()
        self.proc.send_signal(signal.SIGKILL)
        return t

    def stop(self) -> str:
        stop_process(self.proc)
        return self.proc.stdout.read() if self.proc.stdout else ""


class RawClient:
    """A bare protocol client for tests: sends hand-made messages, keeps the latest states."""

    def __init__(self, endpoint: str, prefix: str = "bicell"):
        import threading

        from twin import protocol as P
        from twin.zenoh_cfg import open_session

        self.P, self.prefix = P, prefix
        self.session = open_session(connect=[endpoint], connect_timeout_ms=5000)
        self.states = {}
        self.cv = threading.Condition()
        self.subs = [
            self.session.declare_subscriber(
                P.key(prefix, a, "state"), lambda s, a=a: self._on_state(a, s)
            )
            for a in ("left", "right")
        ]
        self.token = None

    def _on_state(self, arm, sample):
        with self.cv:
            self.states[arm] = self.P.decode_state(sample.payload.to_bytes())
            self.cv.notify_all()

    def wait(self, pred, timeout=10.0) -> bool:
        deadline = time.monotonic() + timeout
        with self.cv:
            while not pred():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cv.wait(min(left, 0.01))
        return True

    def state(self, arm="left"):
        assert self.wait(lambda: arm in self.states), "no state from the twin"
        with self.cv:
            return self.states[arm]

    def declare_executor(self):
        self.token = self.session.liveliness().declare_token(self.P.executor_alive_key(self.prefix))

    def put_servo(self, arm, buf: bytes):
        self.session.put(self.P.key(self.prefix, arm, "servo"), buf)

    def servo(self, arm, session, seq, t, q, qd=None):
        import numpy as np

        qd = np.zeros(6) if qd is None else qd
        self.put_servo(arm, self.P.encode_servo(self.P.Servo(session, seq, t, np.asarray(q), qd)))

    def close(self):
        for h in (self.token, *self.subs):
            if h is not None:
                h.undeclare()
        self.session.close()
