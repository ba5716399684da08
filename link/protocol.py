"""The executor <-> robot protocol (docs/protocol.md): one codec for every side.

High-rate messages (servo setpoints, robot state) and depth camera frames use a
little-endian binary layout with a version byte and a message-type byte; low-rate ones
(gripper commands, info, world objects, camera info) are UTF-8 JSON carrying the same
version. docs/protocol.md documents every byte.

Every receiver validates with the functions here: size, version, type, finite values,
joint limits and step size. A message that fails raises `ProtocolError` whose `fault` is
one bit of `Fault`; the receiver drops it, counts it and reports the bit in its state.
"""

from __future__ import annotations

import enum
import json
import math
import struct
from dataclasses import dataclass, field

import numpy as np

VERSION = 1  #: protocol version, byte 0 of every binary message and "v" of every JSON one
DEFAULT_PREFIX = "bicell"
PERIOD_S = 0.002  #: [s] nominal servo and state period (500 Hz)

MSG_SERVO = 1
MSG_STATE = 2
MSG_DEPTH = 3
SERVO_END = 1 << 0  #: servo flag: last setpoint of the session (apply it, then hold; no fault)

#: servo: version u8, type u8, flags u16, session u32, seq u64, t f64, q 6*f64, qd 6*f64
SERVO_FMT = struct.Struct("<BBHIQd6d6d")
#: state: version u8, type u8, mode u16, faults u32, state_seq u64, t f64,
#: applied_seq u64, applied_t f64, q 6*f64, qd 6*f64, gripper_width f64,
#: gripper_flags u32, gripper_cmd_id u32, dropped u32, received u32, session u32,
#: foreign_faults u32
STATE_FMT = struct.Struct("<BBHIQdQd6d6ddIIIIII")
SERVO_SIZE = SERVO_FMT.size  # 120
STATE_SIZE = STATE_FMT.size  # 168
#: depth frame header: version u8, type u8, flags u16, seq u64, t f64, width u16,
#: height u16, depth_scale f64; then height * width u16 pixels, row-major (0: no depth)
DEPTH_FMT = struct.Struct("<BBHQdHHd")
DEPTH_HEADER_SIZE = DEPTH_FMT.size  # 32
DEPTH_MAX_PX = 4096  #: [px] the largest width or height of a depth frame
DEPTH_SIMULATED = 1 << 0  #: depth flag: rendered by the twin (with its noise model), no camera
CAMERA_INFO_MAX = 4096  #: [bytes] the largest camera info message


class Fault(enum.IntFlag):
    """Fault bits of the state message (latched until the next executor session)."""

    BAD_SIZE = 1 << 0  #: a message of the wrong length was dropped
    BAD_VERSION = 1 << 1  #: a message of another protocol version was dropped
    BAD_TYPE = 1 << 2  #: wrong message type byte, or undecodable JSON
    NOT_FINITE = 1 << 3  #: NaN or inf in a setpoint or command
    JOINT_LIMIT = 1 << 4  #: a setpoint outside the joint ranges
    STEP_TOO_BIG = 1 << 5  #: a setpoint farther from the last one than the velocity limit allows
    SEQ_ORDER = 1 << 6  #: a setpoint whose seq did not increase
    BAD_GRIPPER = 1 << 7  #: an invalid gripper command
    EXECUTOR_LOST = 1 << 8  #: the executor's liveliness token vanished while streaming
    SETPOINT_TIMEOUT = 1 << 9  #: setpoints stopped while streaming
    ROBOT_STOP = 1 << 10  #: protective/emergency stop or driver error reported by the backend
    CLAMPED = 1 << 11  #: a setpoint was clamped before it was applied (bridges)
    FOREIGN = 1 << 12  #: a message not of the owning session was dropped (foreign_faults only)
    HOLD_COMMAND = 1 << 13  #: an explicit hold command ended the session
    BAD_CAMERA = 1 << 14  #: a depth frame or camera info with bad dimensions, scale or fields


#: faults that come from a message that was dropped (never applied)
MESSAGE_FAULTS = (
    Fault.BAD_SIZE
    | Fault.BAD_VERSION
    | Fault.BAD_TYPE
    | Fault.NOT_FINITE
    | Fault.JOINT_LIMIT
    | Fault.STEP_TOO_BIG
    | Fault.SEQ_ORDER
    | Fault.BAD_GRIPPER
)


class Mode(enum.IntEnum):
    """Robot-side mode in the state message."""

    IDLE = 0  #: no executor session: holding the current position
    TRACKING = 1  #: applying streamed setpoints
    HOLD = 2  #: holding after setpoints stopped or the executor vanished
    FAULT = 3  #: stopped by the robot (protective stop, driver error)


class GripperFlag(enum.IntFlag):
    """Gripper bits of the state message."""

    MOVING = 1 << 0  #: the fingers are moving toward the last command
    DONE = 1 << 1  #: the last command finished (width reached, or closed and stalled)
    HELD = 1 << 2  #: closed and stalled on an object (width above the empty-close width)
    FAULT = 1 << 3  #: the gripper reported an error


class ProtocolError(ValueError):
    """A message that must be dropped; `fault` says why (one Fault bit)."""

    def __init__(self, fault: Fault, message: str):
        super().__init__(message)
        self.fault = Fault(fault)


# --- servo ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Servo:
    """One joint setpoint. seq increases by one per period within a session."""

    session: int  #: executor session id (u32); a new id starts a new session on the robot
    seq: int  #: setpoint sequence number (u64)
    t: float  #: [s] time the setpoint is for, on the robot's clock (state t)
    q: np.ndarray  #: (6,) [rad]
    qd: np.ndarray  #: (6,) [rad/s] velocity feed-forward
    flags: int = 0  #: SERVO_END or 0 (other bits reserved, 0)


def encode_servo(sp: Servo) -> bytes:
    return SERVO_FMT.pack(
        VERSION,
        MSG_SERVO,
        sp.flags,
        sp.session,
        sp.seq,
        sp.t,
        *map(float, sp.q),
        *map(float, sp.qd),
    )


def _header(buf: bytes, size: int, msg_type: int, what: str) -> None:
    if len(buf) != size:
        raise ProtocolError(Fault.BAD_SIZE, f"{what}: {len(buf)} bytes, expected {size}")
    if buf[0] != VERSION:
        raise ProtocolError(Fault.BAD_VERSION, f"{what}: version {buf[0]}, expected {VERSION}")
    if buf[1] != msg_type:
        raise ProtocolError(Fault.BAD_TYPE, f"{what}: type {buf[1]}, expected {msg_type}")


def decode_servo(buf: bytes) -> Servo:
    """Decode and check size, version, type and finiteness. Raises ProtocolError."""
    _header(buf, SERVO_SIZE, MSG_SERVO, "servo")
    v = SERVO_FMT.unpack(buf)
    t, q, qd = v[5], np.array(v[6:12]), np.array(v[12:18])
    if not (math.isfinite(t) and np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
        raise ProtocolError(Fault.NOT_FINITE, "servo: non-finite t, q or qd")
    return Servo(session=v[3], seq=v[4], t=t, q=q, qd=qd, flags=v[2])


@dataclass(frozen=True)
class Limits:
    """Joint limits a robot side enforces on every setpoint."""

    q_min: np.ndarray  #: (6,) [rad]
    q_max: np.ndarray  #: (6,) [rad]
    vmax: np.ndarray  #: (6,) [rad/s]
    period: float = PERIOD_S  #: [s]
    step_margin: float = 1.5  #: allowed step = step_margin * vmax * max(dt, period) + step_tol
    step_tol: float = 1e-4  #: [rad]
    start_tol: float = 0.02  #: [rad] first setpoint of a session vs the measured q

    def period_step(self) -> np.ndarray:
        """(6,) [rad] the farthest a servo target moves in one period, vmax * period (with
        rounding slack): what a servo follows; the bridge clamps to it, a drain keeps to it."""
        return self.vmax * self.period * (1 + 1e-9) + 1e-12

    def to_json(self) -> dict:
        return {
            "q_min": self.q_min.tolist(),
            "q_max": self.q_max.tolist(),
            "vmax": self.vmax.tolist(),
            "period_s": self.period,
        }


def ur12e_limits() -> Limits:
    """The UR12e's joint ranges and speed limits (link.robot, read from the MJCF)."""
    from link.robot import ur12e

    d = ur12e()
    return Limits(d.q_min.copy(), d.q_max.copy(), d.vmax.copy())


def check_setpoint(
    sp: Servo,
    lim: Limits,
    q_prev: np.ndarray,
    t_prev: float | None,
    seq_prev: int | None,
) -> None:
    """Check a decoded setpoint against limits and the previous one. Raises ProtocolError.

    q_prev: (6,) last applied setpoint, or the measured q for a session's first setpoint
    (then t_prev and seq_prev are None and the step must be within `start_tol`).
    """
    if np.any(sp.q < lim.q_min) or np.any(sp.q > lim.q_max):
        j = int(np.argmax((sp.q < lim.q_min) | (sp.q > lim.q_max)))
        raise ProtocolError(Fault.JOINT_LIMIT, f"servo seq {sp.seq}: joint {j} outside its range")
    if seq_prev is not None and sp.seq <= seq_prev:
        raise ProtocolError(Fault.SEQ_ORDER, f"servo seq {sp.seq} after {seq_prev}")
    step = np.abs(sp.q - q_prev)
    if t_prev is None:
        allowed = np.full(6, lim.start_tol)
    else:
        allowed = lim.step_margin * lim.vmax * max(sp.t - t_prev, lim.period) + lim.step_tol
    if np.any(step > allowed):
        j = int(np.argmax(step - allowed))
        raise ProtocolError(
            Fault.STEP_TOO_BIG,
            f"servo seq {sp.seq}: joint {j} step {step[j]:.4f} rad > {allowed[j]:.4f}",
        )


# --- state ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class State:
    """What a robot side publishes every period."""

    t: float  #: [s] robot clock (simulated time for the twin)
    q: np.ndarray  #: (6,) [rad] measured
    qd: np.ndarray  #: (6,) [rad/s] measured
    gripper_width: float  #: [m] opening between the pads
    mode: int = Mode.IDLE
    faults: int = 0  #: Fault bits
    state_seq: int = 0  #: increases by one per published state
    applied_seq: int = 0  #: seq of the last setpoint applied (0: none yet)
    applied_t: float = 0.0  #: [s] t of that setpoint
    gripper_flags: int = 0  #: GripperFlag bits
    gripper_cmd_id: int = 0  #: id of the last accepted gripper command
    dropped: int = 0  #: messages dropped as invalid since the robot side started
    received: int = 0  #: servo messages received since the robot side started
    session: int = 0  #: executor session the robot side is in (0: none yet)
    foreign_faults: int = 0  #: Fault bits of dropped messages that were not the session's


def encode_state(s: State) -> bytes:
    return STATE_FMT.pack(
        VERSION,
        MSG_STATE,
        int(s.mode),
        int(s.faults),
        s.state_seq,
        s.t,
        s.applied_seq,
        s.applied_t,
        *map(float, s.q),
        *map(float, s.qd),
        s.gripper_width,
        int(s.gripper_flags),
        s.gripper_cmd_id,
        s.dropped & 0xFFFFFFFF,
        s.received & 0xFFFFFFFF,
        s.session,
        int(s.foreign_faults),
    )


def decode_state(buf: bytes) -> State:
    _header(buf, STATE_SIZE, MSG_STATE, "state")
    v = STATE_FMT.unpack(buf)
    s = State(
        mode=v[2],
        faults=v[3],
        state_seq=v[4],
        t=v[5],
        applied_seq=v[6],
        applied_t=v[7],
        q=np.array(v[8:14]),
        qd=np.array(v[14:20]),
        gripper_width=v[20],
        gripper_flags=v[21],
        gripper_cmd_id=v[22],
        dropped=v[23],
        received=v[24],
        session=v[25],
        foreign_faults=v[26],
    )
    if not (math.isfinite(s.t) and np.all(np.isfinite(s.q)) and math.isfinite(s.gripper_width)):
        raise ProtocolError(Fault.NOT_FINITE, "state: non-finite t, q or gripper width")
    return s


# --- gripper (JSON) ---------------------------------------------------------------------------
@dataclass(frozen=True)
class GripperCommand:
    """Open to `width` (None: full stroke) or close (squeeze with `force`, None: default)."""

    cmd_id: int  #: > 0, increases per command within a session
    close: bool
    width: float | None = None  #: [m]
    force: float | None = None  #: [N]
    session: int = 0
    at_seq: int = 0  #: start when the setpoint with this seq is applied (0: at once)


def _json_object(buf: bytes, what: str, max_bytes: int) -> dict:
    """A JSON message's object: at most max_bytes, a JSON object of this VERSION. Raises
    ProtocolError (BAD_SIZE, BAD_TYPE, BAD_VERSION) naming `what`."""
    if len(buf) > max_bytes:
        raise ProtocolError(Fault.BAD_SIZE, f"{what}: {len(buf)} bytes, at most {max_bytes}")
    try:
        d = json.loads(buf)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        raise ProtocolError(Fault.BAD_TYPE, f"{what}: not JSON") from None
    if not isinstance(d, dict):
        raise ProtocolError(Fault.BAD_TYPE, f"{what}: not a JSON object")
    if d.get("v") != VERSION:
        raise ProtocolError(Fault.BAD_VERSION, f"{what}: version {d.get('v')!r}")
    return d


def encode_gripper(c: GripperCommand) -> bytes:
    d = {"v": VERSION, "id": c.cmd_id, "cmd": "close" if c.close else "open"}
    d.update(width=c.width, force=c.force, session=c.session, at_seq=c.at_seq)
    return json.dumps(d).encode()


def decode_gripper(buf: bytes, stroke: float, max_force: float) -> GripperCommand:
    """Decode and validate a gripper command. Raises ProtocolError (BAD_GRIPPER, ...)."""
    d = _json_object(buf, "gripper", 1024)
    cid, cmd = d.get("id"), d.get("cmd")
    if not isinstance(cid, int) or isinstance(cid, bool) or not 0 < cid < 2**32:
        raise ProtocolError(Fault.BAD_GRIPPER, f"gripper: bad id {cid!r}")
    if cmd not in ("open", "close"):
        raise ProtocolError(Fault.BAD_GRIPPER, f"gripper: cmd {cmd!r}, expected open|close")
    out = {}
    for key, hi in (("width", stroke), ("force", max_force)):
        x = d.get(key)
        if x is None:
            out[key] = None
            continue
        if not isinstance(x, int | float) or isinstance(x, bool):
            raise ProtocolError(Fault.BAD_GRIPPER, f"gripper: {key} {x!r} is not a number")
        if not math.isfinite(x):
            raise ProtocolError(Fault.NOT_FINITE, f"gripper: {key} is not finite")
        if not 0.0 <= x <= hi:
            raise ProtocolError(Fault.BAD_GRIPPER, f"gripper: {key} {x} outside [0, {hi}]")
        out[key] = float(x)
    ints = {}
    for k in ("session", "at_seq"):
        x = d.get(k, 0)
        if not isinstance(x, int) or isinstance(x, bool) or not 0 <= x < 2**63:
            raise ProtocolError(Fault.BAD_GRIPPER, f"gripper: bad {k} {x!r}")
        ints[k] = x
    return GripperCommand(
        cid, cmd == "close", out["width"], out["force"], ints["session"], ints["at_seq"]
    )


# --- hold (JSON) -----------------------------------------------------------------------------
def encode_hold(session: int, reason: str = "") -> bytes:
    """An explicit hold: the arm stops and the session ends (session 0: whatever session)."""
    return json.dumps({"v": VERSION, "session": session, "reason": reason}).encode()


def decode_hold(buf: bytes) -> tuple[int, str]:
    """(session, reason) of a hold command. Raises ProtocolError."""
    d = _json_object(buf, "hold", 1024)
    sid, reason = d.get("session", 0), d.get("reason", "")
    if not isinstance(sid, int) or isinstance(sid, bool) or not 0 <= sid < 2**32:
        raise ProtocolError(Fault.BAD_TYPE, f"hold: bad session {sid!r}")
    return sid, str(reason)[:200]


# --- info and world objects (JSON) -----------------------------------------------------------
@dataclass
class Info:
    """Answer of the `<prefix>/<arm>/info` queryable."""

    arm: str
    model: str  #: e.g. "UR12e (MuJoCo twin)"
    joint_names: list[str]
    limits: Limits
    clock: str  #: "realtime" or "lockstep"
    gripper: dict = field(default_factory=dict)  #: stroke [m], max_force [N], model
    extra: dict = field(default_factory=dict)  #: anything else (task name, ...)

    def encode(self) -> bytes:
        d = {"v": VERSION, "arm": self.arm, "model": self.model, "joint_names": self.joint_names}
        d.update(self.limits.to_json(), clock=self.clock, gripper=self.gripper, extra=self.extra)
        return json.dumps(d).encode()

    @staticmethod
    def decode(buf: bytes) -> Info:
        try:
            d = json.loads(buf)
            if d.get("v") != VERSION:
                raise ProtocolError(Fault.BAD_VERSION, f"info: version {d.get('v')!r}")
            lim = Limits(
                np.array(d["q_min"], float),
                np.array(d["q_max"], float),
                np.array(d["vmax"], float),
                float(d["period_s"]),
            )
            return Info(
                d["arm"], d["model"], d["joint_names"], lim, d["clock"], d["gripper"], d["extra"]
            )
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            if isinstance(e, ProtocolError):
                raise
            raise ProtocolError(Fault.BAD_TYPE, f"info: malformed ({e})") from None


def encode_objects(t: float, poses: dict[str, tuple]) -> bytes:
    """World objects: name -> (pos (3,), quat wxyz (4,)) at simulated time t [s]."""
    objs = {
        k: {"pos": [float(x) for x in p], "quat_wxyz": [float(x) for x in q]}
        for k, (p, q) in poses.items()
    }
    return json.dumps({"v": VERSION, "t": t, "objects": objs}).encode()


def decode_objects(buf: bytes) -> tuple[float, dict[str, tuple[np.ndarray, np.ndarray]]]:
    try:
        d = json.loads(buf)
        if d.get("v") != VERSION:
            raise ProtocolError(Fault.BAD_VERSION, f"objects: version {d.get('v')!r}")
        poses = {
            k: (np.array(o["pos"], float), np.array(o["quat_wxyz"], float))
            for k, o in d["objects"].items()
        }
        return float(d["t"]), poses
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        if isinstance(e, ProtocolError):
            raise
        raise ProtocolError(Fault.BAD_TYPE, f"objects: malformed ({e})") from None


# --- depth camera frames (binary) and camera info (JSON) ----------------------------------
@dataclass(frozen=True)
class DepthFrame:
    """One depth image of a camera, in depth units: metres = depth * scale (0: no depth)."""

    seq: int  #: frame number (u64), +1 per frame of the camera
    t: float  #: [s] capture time (the publisher's wall clock, Unix time)
    scale: float  #: [m] per depth unit, in (0, 1)
    depth: np.ndarray  #: (height, width) uint16
    flags: int = 0  #: DEPTH_SIMULATED or 0 (other bits reserved, 0)

    @property
    def width(self) -> int:
        return int(self.depth.shape[1])

    @property
    def height(self) -> int:
        return int(self.depth.shape[0])


def encode_depth(f: DepthFrame) -> bytes:
    """The frame's header and its pixels; ValueError for an image that is not 2-D uint16 of
    1 … DEPTH_MAX_PX pixels a side."""
    a = np.asarray(f.depth)
    if a.ndim != 2 or a.dtype != np.uint16:
        raise ValueError(f"depth: needs a 2-D uint16 image, got {a.dtype} of shape {a.shape}")
    h, w = a.shape
    if not (1 <= w <= DEPTH_MAX_PX and 1 <= h <= DEPTH_MAX_PX):
        raise ValueError(f"depth: {w} x {h} px, each side must be in [1, {DEPTH_MAX_PX}]")
    head = DEPTH_FMT.pack(VERSION, MSG_DEPTH, f.flags, f.seq, f.t, w, h, f.scale)
    return head + np.ascontiguousarray(a, dtype="<u2").tobytes()


def decode_depth(buf: bytes) -> DepthFrame:
    """Decode and check size, version, type, dimensions, finiteness and the depth scale.
    Raises ProtocolError."""
    n = len(buf)
    if n < DEPTH_HEADER_SIZE:
        raise ProtocolError(
            Fault.BAD_SIZE, f"depth: {n} bytes, shorter than its {DEPTH_HEADER_SIZE}-byte header"
        )
    if buf[0] != VERSION:
        raise ProtocolError(Fault.BAD_VERSION, f"depth: version {buf[0]}, expected {VERSION}")
    if buf[1] != MSG_DEPTH:
        raise ProtocolError(Fault.BAD_TYPE, f"depth: type {buf[1]}, expected {MSG_DEPTH}")
    _, _, flags, seq, t, w, h, scale = DEPTH_FMT.unpack_from(buf)
    if not (1 <= w <= DEPTH_MAX_PX and 1 <= h <= DEPTH_MAX_PX):
        raise ProtocolError(
            Fault.BAD_CAMERA, f"depth: {w} x {h} px, each side must be in [1, {DEPTH_MAX_PX}]"
        )
    size = DEPTH_HEADER_SIZE + 2 * w * h
    if n != size:
        raise ProtocolError(Fault.BAD_SIZE, f"depth: {n} bytes, expected {size} for {w} x {h} px")
    if not (math.isfinite(t) and math.isfinite(scale)):
        raise ProtocolError(Fault.NOT_FINITE, "depth: non-finite t or depth scale")
    if not 0.0 < scale < 1.0:
        raise ProtocolError(Fault.BAD_CAMERA, f"depth: depth scale {scale!r} m outside (0, 1)")
    a = np.frombuffer(buf, dtype="<u2", offset=DEPTH_HEADER_SIZE).reshape(h, w)
    return DepthFrame(seq=seq, t=t, scale=scale, depth=a.astype(np.uint16), flags=flags)


@dataclass(frozen=True)
class CameraInfo:
    """Answer of the `<prefix>/camera/<name>/info` queryable: the camera's intrinsics, its
    optical frame in the world (x right, y down, z forward), its range and its noise."""

    name: str
    width: int  #: [px]
    height: int  #: [px]
    fx: float  #: [px]
    fy: float  #: [px]
    cx: float  #: [px]
    cy: float  #: [px]
    pos: tuple  #: (3,) [m] the optical centre in the world
    quat: tuple  #: (4,) wxyz, the optical frame in the world
    min_depth_m: float  #: depth outside [min, max] is no depth
    max_depth_m: float
    noise: str | dict | None = "d435"  #: a noise model's name, its parameters, None: exact


_INFO_NUMBERS = ("fx", "fy", "cx", "cy", "min_depth_m", "max_depth_m")


def encode_camera_info(c: CameraInfo) -> bytes:
    d = {"v": VERSION, "camera": c.name, "width": int(c.width), "height": int(c.height)}
    d.update({k: float(getattr(c, k)) for k in _INFO_NUMBERS})
    d.update(pos=[float(x) for x in c.pos], quat=[float(x) for x in c.quat], noise=c.noise)
    return json.dumps(d).encode()


def _finite(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def decode_camera_info(buf: bytes) -> CameraInfo:
    """Decode and check the fields' types and ranges. Raises ProtocolError."""
    d = _json_object(buf, "camera info", CAMERA_INFO_MAX)
    fields = ("camera", "width", "height", *_INFO_NUMBERS, "pos", "quat")
    missing = [k for k in fields if k not in d]
    if missing:
        raise ProtocolError(Fault.BAD_TYPE, f"camera info: no '{missing[0]}'")
    name = d["camera"]
    if not isinstance(name, str) or not name or not name.replace("_", "").isalnum():
        raise ProtocolError(Fault.BAD_CAMERA, f"camera info: bad camera name {name!r}")
    what = f"camera info '{name}'"
    for k in ("width", "height"):
        x = d[k]
        if not isinstance(x, int) or isinstance(x, bool) or not 1 <= x <= DEPTH_MAX_PX:
            raise ProtocolError(
                Fault.BAD_CAMERA, f"{what}: {k} {x!r}, expected an integer in [1, {DEPTH_MAX_PX}]"
            )
    for k in (*_INFO_NUMBERS, "pos", "quat"):
        xs = d[k] if k in ("pos", "quat") else [d[k]]
        n = {"pos": 3, "quat": 4}.get(k, 1)
        if not isinstance(xs, list) or len(xs) != n:
            raise ProtocolError(Fault.BAD_CAMERA, f"{what}: {k} must be {n} numbers")
        for x in xs:
            if isinstance(x, float) and not math.isfinite(x):
                raise ProtocolError(Fault.NOT_FINITE, f"{what}: {k} is not finite")
            if not _finite(x):
                raise ProtocolError(Fault.BAD_CAMERA, f"{what}: {k} {x!r} is not a number")
    if d["fx"] <= 0 or d["fy"] <= 0:
        raise ProtocolError(Fault.BAD_CAMERA, f"{what}: fx, fy must be positive")
    if not 0 < d["min_depth_m"] < d["max_depth_m"]:
        raise ProtocolError(Fault.BAD_CAMERA, f"{what}: needs 0 < min_depth_m < max_depth_m")
    if math.hypot(*d["quat"]) < 1e-9:
        raise ProtocolError(Fault.BAD_CAMERA, f"{what}: quat is zero")
    noise = d.get("noise")
    ok = noise is None or (isinstance(noise, str) and 0 < len(noise) <= 32)
    ok = ok or (
        isinstance(noise, dict) and all(_finite(x) or isinstance(x, bool) for x in noise.values())
    )
    if not ok:
        raise ProtocolError(
            Fault.BAD_CAMERA, f"{what}: noise {noise!r}, expected a name, null or numbers"
        )
    return CameraInfo(
        name, d["width"], d["height"], *(float(d[k]) for k in _INFO_NUMBERS[:4]),
        pos=tuple(float(x) for x in d["pos"]), quat=tuple(float(x) for x in d["quat"]),
        min_depth_m=float(d["min_depth_m"]), max_depth_m=float(d["max_depth_m"]), noise=noise,
    )  # fmt: skip


# --- key expressions ------------------------------------------------------------------------
def key(prefix: str, arm: str, what: str) -> str:
    """`<prefix>/<arm>/<what>` with what in servo, gripper, hold, state, info, alive."""
    return f"{prefix}/{arm}/{what}"


def executor_alive_key(prefix: str) -> str:
    return f"{prefix}/executor/alive"


def objects_key(prefix: str) -> str:
    return f"{prefix}/world/objects"


def camera_key(prefix: str, camera: str, what: str) -> str:
    """`<prefix>/camera/<camera>/<what>` with what in depth (frames), info (queryable)."""
    return f"{prefix}/camera/{camera}/{what}"


def describe_faults(bits: int) -> str:
    """'BAD_SIZE|NOT_FINITE' or 'none'."""
    names = [f.name for f in Fault if bits & f]
    return "|".join(names) if names else "none"
