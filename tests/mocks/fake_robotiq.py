"""A fake Robotiq URCap socket server (port 63352 protocol) for tests, on loopback.

ASCII lines: `SET VAR v [VAR v ...]` -> `ack`, `GET VAR` -> `VAR v`. The fingers move from
POS toward PRE at SPE-dependent speed; a close stops on an object at `object_pos` (OBJ 2),
an open reaches its position (OBJ 3). Activation (ACT 1) takes `activate_s` (STA 1 -> 3).
Every line received is logged with its time.monotonic() stamp.
"""

from __future__ import annotations

import socket
import threading
import time


class FakeRobotiq:
    def __init__(self, object_pos: int | None = 200, activate_s: float = 0.05, active=False):
        """object_pos: POS where a close meets the object (None: nothing to grip)."""
        self.object_pos, self.activate_s = object_pos, activate_s
        self.v = {"ACT": 0, "GTO": 0, "STA": 0, "POS": 0, "PRE": 0, "SPE": 255, "FOR": 150}
        self.v.update(OBJ=3, FLT=0)
        if active:
            self.v.update(ACT=1, STA=3)
        self.log: list[tuple[float, str]] = []
        self._t_act = None
        self._t = time.monotonic()
        self._lock = threading.Lock()
        self._srv = socket.socket()
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind(("127.0.0.1", 0))
        self._srv.listen(4)
        self._srv.settimeout(0.2)
        self.port = self._srv.getsockname()[1]
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._accept, daemon=True)]
        self._threads[0].start()

    def _step(self) -> None:
        now = time.monotonic()
        dt, self._t = now - self._t, now
        v = self.v
        if self._t_act is not None and now - self._t_act >= self.activate_s:
            v["STA"], self._t_act = 3, None
        if v["STA"] != 3 or not v["GTO"] or v["OBJ"] != 0:
            return
        speed = 50 + 200 * v["SPE"] / 255  # [POS units/s]
        target = v["PRE"]
        if target > v["POS"] and self.object_pos is not None:
            target = min(target, self.object_pos)
        d = target - v["POS"]
        stepmax = speed * dt
        if abs(d) <= stepmax:
            v["POS"] = target
            if target != v["PRE"]:
                v["OBJ"] = 2
            else:
                v["OBJ"] = 3
        else:
            v["POS"] += stepmax if d > 0 else -stepmax

    def _handle(self, line: str) -> str:
        self.log.append((time.monotonic(), line))
        parts = line.split()
        with self._lock:
            self._step()
            if parts[:1] == ["GET"] and len(parts) == 2 and parts[1] in self.v:
                return f"{parts[1]} {round(self.v[parts[1]])}"
            if parts[:1] == ["SET"] and len(parts) >= 3 and len(parts) % 2 == 1:
                pairs = dict(zip(parts[1::2], map(int, parts[2::2]), strict=True))
                if "ACT" in pairs:
                    self.v["ACT"] = pairs["ACT"]
                    self.v["STA"] = 0
                    self._t_act = time.monotonic() if pairs["ACT"] == 1 else None
                for k in ("SPE", "FOR", "GTO"):
                    if k in pairs:
                        self.v[k] = pairs[k]
                if "POS" in pairs:
                    self.v["PRE"] = pairs["POS"]
                    self.v["OBJ"] = 0
                return "ack"
        return "?"

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            t = threading.Thread(target=self._serve, args=(conn,), daemon=True)
            t.start()
            self._threads.append(t)

    def _serve(self, conn) -> None:
        conn.settimeout(0.2)
        buf = b""
        with conn:
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(1024)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not chunk:
                    return
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    conn.sendall(self._handle(line.decode().strip()).encode() + b"\n")

    def lines(self, prefix: str = "") -> list[str]:
        return [s for _, s in self.log if s.startswith(prefix)]

    def close(self) -> None:
        self._stop.set()
        self._srv.close()
        for t in self._threads:
            t.join(1.0)
