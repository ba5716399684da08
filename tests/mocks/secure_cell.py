"""A secure cell on loopback for tests: credentials and configs in a folder, clients that
open authenticated Zenoh sessions as the executor or viewer user, and hostile traffic."""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh

from link import protocol as P
from link.secure import load_secure, make_credentials, open_secure_session
from tests.executor.exec_helpers import RawClient


@dataclass
class CellConfigs:
    robot: Path
    executor: Path
    viewer: Path
    folder: Path


def write_cell_configs(folder: Path, tls: Path | None = None, mutual: bool = False) -> CellConfigs:
    """users.txt, executor.txt, viewer.txt (0600) and robot/executor/viewer.yaml; with
    tls (a folder made by `python -m link.secure certs`) a tls block in each, mutual TLS
    with mutual."""
    folder = Path(folder)
    cred = make_credentials(folder / "credentials")
    out = {}
    for role, body in (
        ("robot", f"users: {cred['users']}"),
        ("executor", f"credentials: {cred['executor']}"),
        ("viewer", f"credentials: {cred['viewer']}"),
    ):
        out[role] = folder / f"{role}.yaml"
        text = f"role: {role}\n{body}\n"
        if tls is not None:
            own = f"  certificate: {tls / role}.pem\n  private_key: {tls / role}.key\n"
            ca = f"  root_ca_certificate: {tls / 'ca.pem'}\n"
            text += "tls:\n" + (own + ca * mutual if role == "robot" else ca + own * mutual)
            text += "  mutual: true\n" * mutual
        out[role].write_text(text)
    return CellConfigs(out["robot"], out["executor"], out["viewer"], folder)


class SecureClient(RawClient):
    """RawClient on an authenticated session, with a state history and express publishers."""

    def __init__(self, config: Path, endpoint: str, prefix: str = "bicell"):
        self.history: list[tuple[float, str, P.State]] = []  #: (monotonic, arm, state)
        self.pubs = {}
        session = open_secure_session(load_secure(config), connect=[endpoint])
        super().__init__(endpoint, prefix, session=session)

    def _on_state(self, arm, sample):
        s = P.decode_state(sample.payload.to_bytes())
        with self.cv:
            self.states[arm] = s
            self.history.append((time.monotonic(), arm, s))
            del self.history[:-20000]
            self.cv.notify_all()

    def put(self, arm: str, what: str, buf: bytes) -> None:
        k = P.key(self.prefix, arm, what)
        if k not in self.pubs:
            self.pubs[k] = self.session.declare_publisher(
                k, express=True, congestion_control=zenoh.CongestionControl.BLOCK
            )
        self.pubs[k].put(buf)

    def servo(self, arm, session, seq, t, q, flags=0) -> None:
        sp = P.Servo(session, seq, t, np.asarray(q, float), np.zeros(6), flags)
        self.put(arm, "servo", P.encode_servo(sp))

    def close(self) -> None:
        for h in self.pubs.values():
            h.undeclare()
        super().close()


def hostile_messages(rng: np.random.Generator, n: int, q0, owner: int, ended: list[int]):
    """n messages that must all be dropped without touching the owner's session: random
    bytes, wrong sizes, versions and types, NaN/inf, out-of-range joints, huge steps,
    replayed and out-of-order seqs, all under foreign or ended session ids (or none that can
    be read), and junk gripper JSON. Returns [(what, key, bytes)] with what naming the case."""
    q0 = np.asarray(q0, float)
    out = []

    def foreign() -> int:
        while True:
            s = int(rng.integers(1, 2**32 - 1))
            if s != owner:
                return s

    def sp(session, seq, q, t=0.0) -> bytes:
        return P.encode_servo(P.Servo(session, seq, t, q, np.zeros(6)))

    kinds = [
        "random_bytes",
        "short",
        "long",
        "version",
        "type",
        "nan",
        "inf",
        "joint_range",
        "huge_step",
        "replay_ended",
        "out_of_order",
        "foreign_valid",
        "gripper_junk",
        "gripper_foreign",
    ]
    for i in range(n):
        k = kinds[i % len(kinds)]
        key = "servo"
        if k == "random_bytes":
            b = rng.bytes(int(rng.integers(0, 300)))
            if len(b) >= 8 and b[0] == P.VERSION and b[1] == P.MSG_SERVO:
                b = b"\x00" + b[1:]  # never a header that names the owner
        elif k == "short":
            b = sp(foreign(), i, q0)[: int(rng.integers(0, P.SERVO_SIZE))]
        elif k == "long":
            b = sp(foreign(), i, q0) + rng.bytes(int(rng.integers(1, 64)))
        elif k == "version":
            b = bytes([int(rng.integers(2, 256))]) + sp(owner, i, q0)[1:]
        elif k == "type":
            b = sp(owner, i, q0)[:1] + bytes([P.MSG_STATE]) + sp(owner, i, q0)[2:]
        elif k in ("nan", "inf"):
            b = bytearray(sp(foreign(), i, q0))
            struct.pack_into("<d", b, 24 + 8 * int(rng.integers(0, 6)), float(k))
            b = bytes(b)
        elif k == "joint_range":
            q = q0.copy()
            q[2] = 3.3
            b = sp(foreign(), i, q)
        elif k == "huge_step":
            b = sp(foreign(), i, q0 + rng.uniform(-1, 1, 6))
        elif k == "replay_ended":
            b = sp(ended[i % len(ended)], int(rng.integers(1, 100)), q0)
        elif k == "out_of_order":
            b = sp(foreign(), int(rng.integers(0, 5)), q0 + 0.001)
        elif k == "foreign_valid":
            b = sp(foreign(), i, q0 + 0.005)
        elif k == "gripper_junk":
            key = "gripper"
            junk = [b"{", b"[]", b'{"v": 2}', b'{"v": 1, "id": -1, "cmd": "close"}', rng.bytes(50)]
            b = junk[i % len(junk)]
        else:
            key = "gripper"
            d = {"v": 1, "id": i + 1, "cmd": "close", "session": foreign()}
            b = json.dumps(d).encode()
        out.append((k, key, b))
    return out
