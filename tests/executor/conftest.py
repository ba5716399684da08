"""Fixtures for the execution layer: free ports, a twin server subprocess, the scripted plan."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "twin"))  # grasp_scripts


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.stdout.read() if self.proc.stdout else ""


@pytest.fixture
def twin_lockstep():
    tp = TwinProcess(lockstep=True)
    yield tp
    tp.stop()


@pytest.fixture(scope="session")
def cup_plan_path(tmp_path_factory):
    from cup_plan import build_cup_plan

    path = tmp_path_factory.mktemp("plan") / "plan.json"
    build_cup_plan(path)
    return path
