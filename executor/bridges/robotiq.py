"""Robotiq 2F gripper through the Robotiq URCap's socket on the UR controller (port 63352).

ur_rtde 1.6.5's Python wheel has no Robotiq class (docs/libraries.md section 3), so this is a
small client for the URCap's ASCII protocol: `SET VAR value [VAR value ...]\\n` answered by
`ack`, `GET VAR\\n` answered by `VAR value`. Variables used (all 0-255):

| var | meaning |
|---|---|
| ACT | activation request (1: activate) |
| GTO | go to the requested position (1) |
| STA | status: 0 reset, 1 activating, 3 active |
| POS | actual position (0 open ... 255 closed) |
| PRE | echo of the requested position (the request was taken) |
| SPE / FOR | speed / force of the next move |
| OBJ | 0 moving, 1 stopped on an object while opening, 2 while closing, 3 at the position |
| FLT | fault code (0: none) |

`RobotiqGripper` maps protocol gripper commands onto it from a polling thread (the socket is
never touched by the 500 Hz loop): width [m] <-> POS linear over the stroke, force [N] <->
FOR linear up to max_force; the state flags follow OBJ (2 after a close: DONE | HELD).
"""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass

from link import protocol as P

URCAP_PORT = 63352


class GripperError(RuntimeError):
    """The gripper socket failed or the gripper did not activate; str() is one line."""


class RobotiqSocket:
    """Blocking ASCII client of the URCap socket; one request at a time."""

    def __init__(self, host: str, port: int = URCAP_PORT, timeout: float = 1.0):
        self.host, self.port = host, port
        try:
            self._sock = socket.create_connection((host, port), timeout=timeout)
        except OSError as e:
            raise GripperError(
                f"cannot reach the Robotiq URCap at {host}:{port} ({e.strerror or e}): is the "
                "gripper URCap installed and the gripper connected?"
            ) from None
        self._sock.settimeout(timeout)
        self._buf = b""
        self._lock = threading.Lock()

    def _request(self, line: str) -> str:
        with self._lock:
            try:
                self._sock.sendall(line.encode() + b"\n")
                while b"\n" not in self._buf:
                    chunk = self._sock.recv(1024)
                    if not chunk:
                        raise GripperError(f"Robotiq URCap at {self.host} closed the socket")
                    self._buf += chunk
            except OSError as e:
                raise GripperError(f"Robotiq URCap at {self.host}: {e}") from None
            reply, self._buf = self._buf.split(b"\n", 1)
        return reply.decode(errors="replace").strip()

    def set(self, **values: int) -> None:
        """SET A 1 B 2 ... (values clamped to 0-255)."""
        body = " ".join(f"{k} {max(0, min(255, int(v)))}" for k, v in values.items())
        reply = self._request(f"SET {body}")
        if reply != "ack":
            raise GripperError(f"Robotiq URCap refused 'SET {body}': {reply!r}")

    def get(self, var: str) -> int:
        reply = self._request(f"GET {var}")
        parts = reply.split()
        if len(parts) != 2 or parts[0] != var or not parts[1].lstrip("-").isdigit():
            raise GripperError(f"Robotiq URCap: unexpected reply {reply!r} to GET {var}")
        return int(parts[1])

    def close(self) -> None:
        try:
            self._sock.close()
        except OSError:
            pass


@dataclass(frozen=True)
class RobotiqConfig:
    stroke: float = 0.14  #: [m] opening at POS 0 (2F-140; 2F-85: 0.085)
    max_force: float = 125.0  #: [N] grip force at FOR 255 (2F-140 datasheet: 10-125 N)
    speed: int = 255  #: SPE of every move (0-255)
    default_force: float = 60.0  #: [N] when a close command has no force
    poll_period: float = 0.02  #: [s] status polling (50 Hz)
    activate_timeout: float = 5.0  #: [s]


class RobotiqGripper:
    """Protocol gripper on a Robotiq 2F: commands and status through a polling thread."""

    def __init__(self, host: str, port: int = URCAP_PORT, cfg: RobotiqConfig | None = None):
        self.cfg = cfg or RobotiqConfig()
        self.model = f"Robotiq 2F (URCap socket {host}:{port})"
        self.sock = RobotiqSocket(host, port)
        self._activate()
        self._lock = threading.Lock()
        self._pending: P.GripperCommand | None = None
        self._active: P.GripperCommand | None = None
        self._want_pos = 0
        self._taken = True  # PRE echoed the active request
        self._pos, self._obj, self._flt = self.sock.get("POS"), 3, 0
        self.error = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True, name="robotiq")
        self._thread.start()

    @property
    def stroke(self) -> float:
        return self.cfg.stroke

    @property
    def max_force(self) -> float:
        return self.cfg.max_force

    def _activate(self) -> None:
        s = self.sock
        if s.get("STA") == 3:
            return
        s.set(ACT=0)
        s.set(ACT=1, GTO=1)
        deadline = time.monotonic() + self.cfg.activate_timeout
        while s.get("STA") != 3:
            if time.monotonic() > deadline:
                raise GripperError("Robotiq gripper did not activate (STA never reached 3)")
            time.sleep(0.02)

    # --- mapping ----------------------------------------------------------------------------
    def width_to_pos(self, width: float | None) -> int:
        if width is None:
            return 0
        return max(0, min(255, round(255 * (1.0 - width / self.cfg.stroke))))

    def pos_to_width(self, pos: int) -> float:
        return self.cfg.stroke * (1.0 - pos / 255.0)

    def force_to_for(self, force: float | None) -> int:
        f = self.cfg.default_force if force is None else force
        return max(0, min(255, round(255 * f / self.cfg.max_force)))

    # --- the bridge's side (loop thread) ----------------------------------------------------
    def command(self, cmd: P.GripperCommand) -> None:
        with self._lock:
            self._pending = cmd

    def status(self) -> tuple[float, int]:
        """(width [m], P.GripperFlag bits) from the last poll."""
        with self._lock:
            width = self.pos_to_width(self._pos)
            c, obj = self._active, self._obj
            if self.error or self._flt:
                return width, int(P.GripperFlag.FAULT)
            if self._pending is not None or (c is not None and (not self._taken or obj == 0)):
                return width, int(P.GripperFlag.MOVING)
            if c is None:
                return width, int(P.GripperFlag.DONE)
            f = P.GripperFlag.DONE
            if c.close and obj == 2:
                f |= P.GripperFlag.HELD
            return width, int(f)

    # --- polling thread ---------------------------------------------------------------------
    def _poll(self) -> None:
        s = self.sock
        while not self._stop.wait(self.cfg.poll_period):
            try:
                with self._lock:
                    cmd, self._pending = self._pending, None
                    if cmd is not None:  # MOVING until PRE echoes it and OBJ leaves 0
                        pos = 255 if cmd.close else self.width_to_pos(cmd.width)
                        self._active, self._want_pos, self._taken = cmd, pos, False
                if cmd is not None:
                    force = self.force_to_for(cmd.force if cmd.close else None)
                    s.set(POS=pos, SPE=self.cfg.speed, FOR=force, GTO=1)
                pos, obj, flt = s.get("POS"), s.get("OBJ"), s.get("FLT")
                taken = self._taken or s.get("PRE") == self._want_pos
                with self._lock:
                    self._pos, self._obj, self._flt, self._taken = pos, obj, flt, taken
            except GripperError as e:
                with self._lock:
                    self.error = str(e)
                return

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()
