"""Depth images on Zenoh keys: a camera driver's stand-in and the perception's receiver.

Each camera publishes its depth frames (link.protocol's binary `depth` message, uint16 depth
units) on `<prefix>/camera/<name>/depth` and answers `<prefix>/camera/<name>/info` (JSON
`camera info`: intrinsics, pose, range, noise) as a queryable, like the arms' info
(docs/protocol.md). `collect_depth` waits for one frame of each camera and returns
(cameras, depth images [m]) exactly as twin.depth_files.read_depth_set does for a depth set.

    python -m twin.depth_stream publish cup                       # the twin's cameras, noisy
    python -m twin.depth_stream publish --from-files runs/depth_cup --count 20
    python -m twin.depth_stream collect --out runs/depth_cup_zenoh   # frames -> a depth set
    python -m twin.depth_stream estimate cup                      # frames -> the object's pose

The publisher listens (default tcp/127.0.0.1:7450), the receiver connects, as the robot side
and the executor do; both take --listen and --connect (repeatable) and --prefix.

In a secure cell (`--secure CONFIG`, link.secure, docs/deploy.md) both connect to the robot
side (default tcp/127.0.0.1:7447, rewritten to tls/ when the config has tls), which
authenticates them and applies the cell's ACL and routes the frames: `publish` with a
`camera` config (it may only put depth frames and answer its info), `collect` and
`estimate` with an `executor` or `viewer` config. The prefix is the config's; a config that
cannot be used, a --prefix that differs from it, --listen, or a refused session is one line
and exit 2.

    python -m twin.depth_stream publish cup --secure deploy/camera.yaml --connect tcp/ROBOT:7447
    python -m twin.depth_stream estimate cup --secure deploy/executor.yaml --connect tcp/ROBOT:7447
"""

from __future__ import annotations

import argparse
import os
import secrets
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from link import protocol as P
from link.zenoh_cfg import (
    DEFAULT_CAMERA_ENDPOINT,
    DEFAULT_ENDPOINT,
    DEFAULT_LEASE_MS,
    open_session,
)
from twin.camera_section import NOISE_DEFAULTS, CameraConfig, parse_camera
from twin.depth_files import (
    DEPTH_SCALE,
    INDEX,
    estimate_from_depths,
    read_depth_units,
    render_depths,
    report_estimate,
    to_metres,
    to_units,
    write_depth_set,
)
from twin.poses import mat_to_quat

DEFAULT_RATE_HZ = 2.0
DEFAULT_TIMEOUT_S = 10.0
#: the secure roles each command runs as (link.secure): the camera publishes, the planner
#: side (the executor's user) and the viewers receive
SECURE_ROLES = {"publish": ("camera",), "receive": ("executor", "viewer")}


class DepthStreamError(ValueError):
    """A camera that did not answer, a frame or an info that does not decode: one line."""


# --- CameraConfig <-> camera info ---------------------------------------------------------
def camera_info(cam: CameraConfig) -> P.CameraInfo:
    """The camera's info message: its fields, the noise as its model's name where it is the
    D435 model's defaults."""
    T = cam.T_world_cam
    noise = cam.noise
    if noise is not None and noise == NOISE_DEFAULTS:
        noise = "d435"
    return P.CameraInfo(
        name=cam.name,
        width=cam.width,
        height=cam.height,
        fx=cam.fx,
        fy=cam.fy,
        cx=cam.cx,
        cy=cam.cy,
        pos=tuple(float(v) for v in T[:3, 3]),
        quat=tuple(float(v) for v in mat_to_quat(T[:3, :3])),
        min_depth_m=cam.min_depth_m,
        max_depth_m=cam.max_depth_m,
        noise=noise,
    )


def camera_from_info(info: P.CameraInfo) -> CameraConfig:
    """The info's camera, checked as a cell config's camera is (ValueError, one line)."""
    raw = {
        "pos": list(info.pos),
        "quat": list(info.quat),
        "width": info.width,
        "height": info.height,
        "fx": info.fx,
        "fy": info.fy,
        "cx": info.cx,
        "cy": info.cy,
        "min_depth_m": info.min_depth_m,
        "max_depth_m": info.max_depth_m,
        "noise": info.noise,
    }
    return parse_camera(info.name, raw)


# --- publisher ----------------------------------------------------------------------------
class DepthPublisher:
    """Publishes fixed depth images (uint16 units of `scale` [m]) of `cameras`, one frame per
    camera per `publish_round`, and answers each camera's info queryable."""

    def __init__(self, session, prefix, cameras, units, scale: float, flags: int = 0):
        if len(cameras) != len(units):
            raise ValueError(f"{len(cameras)} cameras but {len(units)} images")
        self.prefix, self.cameras, self.scale, self.flags = prefix, tuple(cameras), scale, flags
        self.units = [np.ascontiguousarray(u, dtype=np.uint16) for u in units]
        for c, u in zip(self.cameras, self.units, strict=True):
            if u.shape != (c.height, c.width):
                raise ValueError(
                    f"camera '{c.name}': image {u.shape[1]} x {u.shape[0]} px, "
                    f"the camera is {c.width} x {c.height}"
                )
        self.seq = 0
        self._pubs = [
            session.declare_publisher(P.camera_key(prefix, c.name, "depth")) for c in self.cameras
        ]
        self._queryables = [self._answer(session, c) for c in self.cameras]

    def _answer(self, session, cam: CameraConfig):
        k = P.camera_key(self.prefix, cam.name, "info")
        buf = P.encode_camera_info(camera_info(cam))
        return session.declare_queryable(k, lambda query: query.reply(k, buf))

    def publish_round(self) -> None:
        self.seq += 1
        for pub, u in zip(self._pubs, self.units, strict=True):
            pub.put(P.encode_depth(P.DepthFrame(self.seq, time.time(), self.scale, u, self.flags)))

    def run(self, rate: float = DEFAULT_RATE_HZ, count: int | None = None, stop=None) -> int:
        """Publish a round every 1/rate s, `count` rounds (None: until `stop` is set); the
        number of rounds published."""
        stop = stop or threading.Event()
        period, t0, n = 1.0 / rate, time.monotonic(), 0
        while (count is None or n < count) and not stop.is_set():
            self.publish_round()
            n += 1
            if count is None or n < count:
                stop.wait(max(0.0, t0 + n * period - time.monotonic()))
        return n

    def close(self) -> None:
        for x in (*self._pubs, *self._queryables):
            x.undeclare()


def task_source(task, seed: int = 0, cell=None):
    """(cameras, units, scale, flags): the twin's cameras at the task's initial state, with
    their noise model (twin.depth_files.render_depths), in 1 mm units."""
    cameras, depths = render_depths(task, seed, cell)
    return cameras, [to_units(z, DEPTH_SCALE) for z in depths], DEPTH_SCALE, P.DEPTH_SIMULATED


def files_source(folder):
    """(cameras, units, scale, flags): a depth set's images as stored."""
    cameras, units, scale = read_depth_units(folder)
    return cameras, units, scale, 0


# --- receiver -----------------------------------------------------------------------------
def _camera_of(key_expr) -> str:
    parts = str(key_expr).split("/")
    return parts[-2] if len(parts) >= 3 else str(key_expr)


def query_cameras(session, prefix: str = P.DEFAULT_PREFIX, names=None, timeout=DEFAULT_TIMEOUT_S):
    """The cameras (CameraConfig) answering `<prefix>/camera/<name>/info`: those named, in
    that order, or every one that answers `<prefix>/camera/*/info` (sorted by name), asked
    again for up to `timeout` [s]; DepthStreamError naming what did not answer."""
    deadline = time.monotonic() + timeout
    found: dict[str, CameraConfig] = {}
    wanted = list(names) if names else None
    while True:
        left = deadline - time.monotonic()
        for r in session.get(P.camera_key(prefix, "*", "info"), timeout=max(0.1, min(left, 2))):
            if r.ok is None:
                raise DepthStreamError(
                    f"{prefix}/camera/*/info: an error reply ({r.err.payload.to_bytes()[:200]!r})"
                )
            key = str(r.ok.key_expr)
            try:
                info = P.decode_camera_info(r.ok.payload.to_bytes())
                if info.name != _camera_of(key):
                    raise ValueError(f"it names camera '{info.name}'")
                found[info.name] = camera_from_info(info)
            except ValueError as e:
                raise DepthStreamError(f"{key}: bad camera info: {e}") from None
        if wanted is not None and all(n in found for n in wanted):
            return tuple(found[n] for n in wanted)
        if wanted is None and found:
            return tuple(found[n] for n in sorted(found))
        if time.monotonic() >= deadline:
            break
        time.sleep(min(0.1, max(0.0, deadline - time.monotonic())))
    if wanted is None:
        key = P.camera_key(prefix, "*", "info")
        raise DepthStreamError(f"no camera answered {key} within {timeout:g} s")
    n = next(n for n in wanted if n not in found)
    others = f" (answered: {', '.join(sorted(found))})" if found else ""
    raise DepthStreamError(
        f"camera '{n}' did not answer {P.camera_key(prefix, n, 'info')} "
        f"within {timeout:g} s{others}"
    )


def collect_frames(
    session, prefix: str = P.DEFAULT_PREFIX, names=None, timeout: float = DEFAULT_TIMEOUT_S
) -> tuple[tuple[CameraConfig, ...], list[P.DepthFrame]]:
    """The cameras (named, or found through `<prefix>/camera/*/info`) and the latest depth
    frame of each, within `timeout` [s] in all. A frame that does not decode or does not fit
    its camera's info, or a camera silent for the timeout: DepthStreamError, one line."""
    t_end = time.monotonic() + timeout
    lock, arrived = threading.Lock(), threading.Event()
    frames: dict[str, P.DepthFrame] = {}
    bad: dict[str, str] = {}

    def on_depth(sample) -> None:
        name = _camera_of(sample.key_expr)
        try:
            f = P.decode_depth(sample.payload.to_bytes())
        except P.ProtocolError as e:
            with lock:
                bad.setdefault(name, f"{sample.key_expr}: malformed depth frame ({e})")
        else:
            with lock:
                frames[name] = f
        arrived.set()

    sub = session.declare_subscriber(P.camera_key(prefix, "*", "depth"), on_depth)
    try:
        cameras = query_cameras(session, prefix, names, timeout)
        want = [c.name for c in cameras]
        while True:
            with lock:
                got = {n: frames[n] for n in want if n in frames}
                err = next((bad[n] for n in want if n in bad), None)
            if err is not None:
                raise DepthStreamError(err)
            if len(got) == len(want):
                break
            left = t_end - time.monotonic()
            if left <= 0:
                n = next(n for n in want if n not in got)
                raise DepthStreamError(
                    f"no depth frame from camera '{n}' on "
                    f"{P.camera_key(prefix, n, 'depth')} within "
                    f"{timeout:g} s"
                )
            arrived.wait(min(left, 0.5))
            arrived.clear()
    finally:
        sub.undeclare()
    for cam in cameras:
        f = got[cam.name]
        if (f.width, f.height) != (cam.width, cam.height):
            raise DepthStreamError(
                f"{P.camera_key(prefix, cam.name, 'depth')}: {f.width} x "
                f"{f.height} px, its info says {cam.width} x "
                f"{cam.height}"
            )
    return cameras, [got[c.name] for c in cameras]


def collect_depth(
    session, prefix: str = P.DEFAULT_PREFIX, names=None, timeout: float = DEFAULT_TIMEOUT_S
) -> tuple[tuple[CameraConfig, ...], list[np.ndarray]]:
    """One depth frame of each camera (collect_frames) -> (cameras, depth images [m],
    float32, 0 where there is none) exactly as twin.depth_files.read_depth_set returns a
    depth set's."""
    cameras, frames = collect_frames(session, prefix, names, timeout)
    return cameras, _metres(cameras, frames)


def write_set_atomically(out, cameras, depths, scale: float = DEPTH_SCALE) -> Path:
    """A depth set written into a temporary folder beside `out`, then renamed to it: `out`
    is either the whole new set or as it was. An existing `out` is replaced only when it is
    a depth set or an empty folder (ValueError otherwise)."""
    out = Path(out)
    if out.exists() and not (out.is_dir() and ((out / INDEX).is_file() or not any(out.iterdir()))):
        raise ValueError(f"{out}: exists and is not a depth set; not replaced")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.{os.getpid()}.{secrets.token_hex(4)}"
    tmp.mkdir()  # (not mkdtemp: the set gets the umask's mode, as write_depth_set's files)
    try:
        write_depth_set(tmp, cameras, depths, scale)
        if out.exists():
            old = tmp.with_name(tmp.name + ".old")
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


# --- command line -------------------------------------------------------------------------
def _endpoints(args, role: str) -> dict:
    listen, connect = list(args.listen or []), list(args.connect or [])
    if not listen and not connect:
        (listen if role == "publish" else connect).append(DEFAULT_CAMERA_ENDPOINT)
    return {"listen": listen, "connect": connect}


class _Link:
    """How a command opens its session: plain (as given) or secure (args.secure)."""

    def __init__(self, args, role: str):
        self.sc = None
        self.prefix = args.prefix or P.DEFAULT_PREFIX
        if args.secure is None:
            self.ep = _endpoints(args, role)
            return
        from link.secure import load_secure

        sc = self.sc = load_secure(args.secure, role=SECURE_ROLES[role])  # SecureConfigError
        if args.listen:
            raise ValueError(
                f"--listen with --secure: the {sc.role} role connects to the robot side, which "
                "authenticates it and applies the cell's ACL (give --connect ENDPOINT)"
            )
        if args.prefix not in (None, sc.prefix):
            raise ValueError(f"--prefix {args.prefix} but {sc.path} says {sc.prefix}")
        self.prefix = sc.prefix
        self.ep = {"listen": [], "connect": list(args.connect or [DEFAULT_ENDPOINT])}

    @property
    def where(self) -> str:
        if self.sc is None:
            return _where(self.ep)
        return ", ".join(self.sc.endpoint(e) for e in self.ep["connect"])

    @property
    def note(self) -> str:
        """What the session puts in force (the start line's end)."""
        return "no authentication, no acl" if self.sc is None else self.sc.describe()

    def open(self, lease_ms: int, connect_timeout_ms: int | None = None):
        """The session; zenoh.ZError (link.secure.AuthError: refused) when it cannot open."""
        if self.sc is None:
            return open_session(**self.ep, lease_ms=lease_ms, connect_timeout_ms=connect_timeout_ms)
        from link.secure import open_secure_session

        return open_secure_session(
            self.sc, connect=self.ep["connect"], lease_ms=lease_ms,
            connect_timeout_ms=connect_timeout_ms or 3000,
        )  # fmt: skip


def _add_zenoh_args(p, role: str) -> None:
    side = "listens" if role == "publish" else "connects"
    p.add_argument(
        "--prefix", default=None, help="key prefix (default bicell; with --secure the config's)"
    )
    roles = " or ".join(SECURE_ROLES[role])
    p.add_argument(
        "--secure",
        default=None,
        metavar="CONFIG",
        help=f"a {roles} secure config (link.secure, docs/deploy.md): authenticated, through "
        f"the robot side's ACL; connects (default {DEFAULT_ENDPOINT}), never listens",
    )
    p.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"endpoint to listen on (repeatable; when neither --listen nor "
        f"--connect is given it {side} on {DEFAULT_CAMERA_ENDPOINT})",
    )
    p.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="endpoint to connect to (repeatable)",
    )
    p.add_argument("--lease-ms", type=int, default=DEFAULT_LEASE_MS, help="Zenoh lease [ms]")


def _add_receive_args(p) -> None:
    p.add_argument(
        "--camera",
        action="append",
        default=None,
        metavar="NAME",
        help="a camera to wait for (repeatable; default: every camera answering "
        "<prefix>/camera/*/info)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=DEFAULT_TIMEOUT_S,
        help=f"[s] to connect, then for the info and a frame of every camera (default "
        f"{DEFAULT_TIMEOUT_S:g})",
    )
    _add_zenoh_args(p, "receive")


def _where(ep: dict) -> str:
    return ", ".join(ep["listen"] + ep["connect"])


def _publish(args) -> int:
    import zenoh

    if (args.task is None) == (args.from_files is None):
        print("error: publish needs a TASK or --from-files DIR (one of them)", file=sys.stderr)
        return 2
    if not args.rate > 0 or (args.count is not None and args.count < 1):
        print("error: --rate must be > 0 Hz and --count >= 1", file=sys.stderr)
        return 2
    if args.from_files is not None:
        cameras, units, scale, flags = files_source(args.from_files)
        what = str(args.from_files)
    else:
        cameras, units, scale, flags = task_source(args.task, args.seed)
        what = f"{args.task} (the twin's cameras, seed {args.seed})"
    from link.secure import AuthError

    link = _Link(args, "publish")
    try:
        session = link.open(args.lease_ms)
    except AuthError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except zenoh.ZError as e:
        print(f"error: cannot open {link.where}: {str(e).split(' at ')[0]}", file=sys.stderr)
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        pub = DepthPublisher(session, link.prefix, cameras, units, scale, flags)
        names = ", ".join(c.name for c in cameras)
        print(
            f"publishing {what}: {len(cameras)} cameras ({names}) on "
            f"{P.camera_key(link.prefix, '<name>', 'depth')} at {args.rate:g} Hz via "
            f"{link.where}; {link.note}",
            flush=True,
        )
        n = pub.run(args.rate, args.count, stop)
        pub.close()
    finally:
        session.close()
    print(f"published {n} frames per camera", file=sys.stderr, flush=True)
    return 0


def _receive(args) -> tuple[tuple[CameraConfig, ...], list[P.DepthFrame]]:
    import zenoh

    from link.secure import AuthError

    link = _Link(args, "receive")
    try:
        t_ms = max(100, int(1000 * args.timeout))
        session = link.open(args.lease_ms, connect_timeout_ms=t_ms)
    except AuthError as e:
        raise DepthStreamError(str(e)) from None
    except zenoh.ZError as e:
        msg = str(e).split(" at ")[0]
        raise DepthStreamError(f"no camera publisher answered on {link.where} ({msg})") from None
    try:
        return collect_frames(session, link.prefix, args.camera, args.timeout)
    finally:
        session.close()


def _metres(cameras, frames) -> list[np.ndarray]:
    return [to_metres(f.depth, f.scale, c) for c, f in zip(cameras, frames, strict=True)]


def _collect(args) -> int:
    cameras, frames = _receive(args)
    # one set has one depth scale: the finest of the frames' (the same for one driver)
    scale = min(f.scale for f in frames)
    out = write_set_atomically(args.out, cameras, _metres(cameras, frames), scale)
    print(f"wrote {out} ({', '.join(c.name for c in cameras)})")
    return 0


def _estimate(args) -> int:
    from twin.task import load_task

    load_task(args.task)  # a bad task fails before any waiting
    cameras, frames = _receive(args)
    est = estimate_from_depths(args.task, cameras, _metres(cameras, frames), seed=args.seed)
    print(report_estimate(args.task, est))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m twin.depth_stream", description=__doc__.split("\n")[0]
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser(
        "publish", help="publish depth frames and camera info (a camera driver's stand-in)"
    )
    p.add_argument(
        "task",
        nargs="?",
        default=None,
        help="render the twin's cameras at this task's initial state",
    )
    p.add_argument("--from-files", default=None, metavar="DIR", help="publish a depth set")
    p.add_argument("--seed", type=int, default=0, help="the noise model's seed (with TASK)")
    p.add_argument(
        "--rate",
        type=float,
        default=DEFAULT_RATE_HZ,
        help=f"[Hz] frames per camera per second (default {DEFAULT_RATE_HZ:g})",
    )
    p.add_argument(
        "--count",
        type=int,
        default=None,
        help="frames per camera, then exit (default: until SIGINT/SIGTERM)",
    )
    _add_zenoh_args(p, "publish")
    p.set_defaults(fn=_publish)
    c = sub.add_parser("collect", help="one frame of each camera -> a depth set")
    c.add_argument("--out", required=True, metavar="DIR", help="the depth set's folder")
    _add_receive_args(c)
    c.set_defaults(fn=_collect)
    e = sub.add_parser("estimate", help="one frame of each camera -> the object's pose")
    e.add_argument("task", help="a built-in task name or a task file")
    e.add_argument("--seed", type=int, default=0)
    _add_receive_args(e)
    e.set_defaults(fn=_estimate)
    args = ap.parse_args(argv)
    from twin.cell import CellConfigError
    from twin.task import TaskError

    try:
        return args.fn(args)
    except (ValueError, TaskError, CellConfigError, RuntimeError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
