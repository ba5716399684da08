"""Codec round trips and validation of the executor <-> robot protocol."""

import json
import struct

import numpy as np
import pytest

from link import protocol as P

LIM = P.ur12e_limits()
Q0 = np.array([0.1, -1.5, 1.4, -1.6, -1.57, 0.2])


def _servo(seq=1, t=0.002, q=Q0, qd=None, session=7):
    return P.Servo(
        session=session, seq=seq, t=t, q=np.asarray(q, float), qd=np.zeros(6) if qd is None else qd
    )


def test_servo_round_trip_and_layout():
    sp = _servo(seq=123456789012, t=1.25, qd=np.arange(6) * 0.1)
    buf = P.encode_servo(sp)
    assert len(buf) == P.SERVO_SIZE == 120
    assert buf[0] == P.VERSION and buf[1] == P.MSG_SERVO
    # documented offsets (docs/protocol.md)
    assert struct.unpack_from("<I", buf, 4)[0] == 7
    assert struct.unpack_from("<Q", buf, 8)[0] == 123456789012
    assert struct.unpack_from("<d", buf, 16)[0] == 1.25
    assert struct.unpack_from("<6d", buf, 24) == tuple(Q0)
    back = P.decode_servo(buf)
    assert back.seq == sp.seq and back.session == 7 and back.t == 1.25
    np.testing.assert_array_equal(back.q, sp.q)
    np.testing.assert_array_equal(back.qd, sp.qd)


def test_state_round_trip_and_layout():
    s = P.State(
        t=3.5,
        q=Q0,
        qd=np.ones(6) * -0.5,
        gripper_width=0.042,
        mode=P.Mode.TRACKING,
        faults=P.Fault.NOT_FINITE | P.Fault.BAD_SIZE,
        state_seq=99,
        applied_seq=98,
        applied_t=3.498,
        gripper_flags=P.GripperFlag.HELD | P.GripperFlag.DONE,
        gripper_cmd_id=4,
        dropped=3,
        received=1000,
        session=77,
    )
    buf = P.encode_state(s)
    assert len(buf) == P.STATE_SIZE == 168
    assert struct.unpack_from("<Q", buf, 24)[0] == 98
    assert struct.unpack_from("<6d", buf, 40) == tuple(Q0)
    assert struct.unpack_from("<d", buf, 136)[0] == 0.042
    assert struct.unpack_from("<6I", buf, 144) == (int(s.gripper_flags), 4, 3, 1000, 77, 0)
    b = P.decode_state(buf)
    assert (b.state_seq, b.applied_seq, b.dropped, b.received, b.session) == (99, 98, 3, 1000, 77)
    assert (b.t, b.applied_t, b.gripper_cmd_id) == (3.5, 3.498, 4)
    np.testing.assert_array_equal(b.q, Q0)
    assert b.mode == P.Mode.TRACKING and b.faults == s.faults and b.gripper_width == 0.042


@pytest.mark.parametrize(
    "mutate,fault",
    [
        (lambda b: b[:-1], P.Fault.BAD_SIZE),
        (lambda b: b + b"\0", P.Fault.BAD_SIZE),
        (lambda b: b"", P.Fault.BAD_SIZE),
        (lambda b: bytes([2]) + b[1:], P.Fault.BAD_VERSION),
        (lambda b: b[:1] + bytes([P.MSG_STATE]) + b[2:], P.Fault.BAD_TYPE),
        (lambda b: b[:24] + struct.pack("<d", float("nan")) + b[32:], P.Fault.NOT_FINITE),
        (lambda b: b[:16] + struct.pack("<d", float("inf")) + b[24:], P.Fault.NOT_FINITE),
        (lambda b: b[:72] + struct.pack("<d", float("nan")) + b[80:], P.Fault.NOT_FINITE),
    ],
)
def test_decode_servo_rejects(mutate, fault):
    buf = mutate(P.encode_servo(_servo()))
    with pytest.raises(P.ProtocolError) as e:
        P.decode_servo(buf)
    assert e.value.fault == fault


def test_check_setpoint_limits_step_and_order():
    P.check_setpoint(_servo(seq=1), LIM, Q0 + 0.01, None, None)  # first: within start_tol
    with pytest.raises(P.ProtocolError, match="step") as e:
        P.check_setpoint(_servo(seq=1), LIM, Q0 + 0.05, None, None)
    assert e.value.fault == P.Fault.STEP_TOO_BIG
    # next setpoint 2 ms later: elbow may move up to 1.5 * 3.142 * 0.002 ~ 9.4 mrad
    q = Q0.copy()
    q[2] += 0.009
    P.check_setpoint(_servo(seq=2, t=0.004, q=q), LIM, Q0, 0.002, 1)
    q[2] += 0.005
    with pytest.raises(P.ProtocolError) as e:
        P.check_setpoint(_servo(seq=2, t=0.004, q=q), LIM, Q0, 0.002, 1)
    assert e.value.fault == P.Fault.STEP_TOO_BIG
    with pytest.raises(P.ProtocolError) as e:
        P.check_setpoint(_servo(seq=1, t=0.004), LIM, Q0, 0.002, 1)
    assert e.value.fault == P.Fault.SEQ_ORDER
    q = Q0.copy()
    q[2] = 3.3  # elbow range is +-pi
    with pytest.raises(P.ProtocolError, match="joint 2") as e:
        P.check_setpoint(_servo(seq=2, q=q), LIM, q, 0.002, 1)
    assert e.value.fault == P.Fault.JOINT_LIMIT


def test_gripper_round_trip_and_rejects():
    c = P.GripperCommand(cmd_id=3, close=False, width=0.08, force=None, session=9)
    assert P.decode_gripper(P.encode_gripper(c), 0.14, 100.0) == c
    c = P.GripperCommand(cmd_id=4, close=True, force=60.0)
    assert P.decode_gripper(P.encode_gripper(c), 0.14, 100.0) == c
    bad = [
        (b"not json", P.Fault.BAD_TYPE),
        (b"[1]", P.Fault.BAD_TYPE),
        (json.dumps({"v": 2, "id": 1, "cmd": "open"}).encode(), P.Fault.BAD_VERSION),
        (json.dumps({"v": 1, "id": 0, "cmd": "open"}).encode(), P.Fault.BAD_GRIPPER),
        (json.dumps({"v": 1, "id": 1, "cmd": "squeeze"}).encode(), P.Fault.BAD_GRIPPER),
        (json.dumps({"v": 1, "id": 1, "cmd": "open", "width": 0.5}).encode(), P.Fault.BAD_GRIPPER),
        (b'{"v": 1, "id": 1, "cmd": "open", "width": NaN}', P.Fault.NOT_FINITE),
        (b" " * 2000, P.Fault.BAD_SIZE),
    ]
    for buf, fault in bad:
        with pytest.raises(P.ProtocolError) as e:
            P.decode_gripper(buf, 0.14, 100.0)
        assert e.value.fault == fault, buf


def test_info_and_objects_round_trip():
    info = P.Info("left", "UR12e (twin)", ["a"] * 6, LIM, "lockstep", {"stroke": 0.14}, {"x": 1})
    back = P.Info.decode(info.encode())
    assert back.arm == "left" and back.clock == "lockstep" and back.gripper == {"stroke": 0.14}
    np.testing.assert_array_equal(back.limits.vmax, LIM.vmax)
    t, poses = P.decode_objects(P.encode_objects(1.5, {"object": ([1, 2, 3], [1, 0, 0, 0])}))
    assert t == 1.5
    np.testing.assert_array_equal(poses["object"][0], [1, 2, 3])
    with pytest.raises(P.ProtocolError):
        P.Info.decode(b'{"v": 1}')
    assert P.describe_faults(P.Fault.BAD_SIZE | P.Fault.NOT_FINITE) == "BAD_SIZE|NOT_FINITE"
    assert P.describe_faults(0) == "none"


# --- depth frames and camera info ---------------------------------------------------------
def _depth_frame(w=5, h=3):
    depth = (np.arange(w * h, dtype=np.uint16) * 1000).reshape(h, w)
    depth[0, 0], depth[-1, -1] = 0, 65535
    return P.DepthFrame(seq=42, t=1767000000.25, scale=0.001, depth=depth, flags=P.DEPTH_SIMULATED)


def test_depth_round_trip_and_layout():
    f = _depth_frame()
    buf = P.encode_depth(f)
    assert P.DEPTH_HEADER_SIZE == 32 and len(buf) == 32 + 2 * 5 * 3
    assert buf[0] == P.VERSION and buf[1] == P.MSG_DEPTH == 3
    # documented offsets (docs/protocol.md)
    assert struct.unpack_from("<H", buf, 2)[0] == P.DEPTH_SIMULATED
    assert struct.unpack_from("<Q", buf, 4)[0] == 42
    assert struct.unpack_from("<d", buf, 12)[0] == 1767000000.25
    assert struct.unpack_from("<HH", buf, 20) == (5, 3)
    assert struct.unpack_from("<d", buf, 24)[0] == 0.001
    assert struct.unpack_from("<3H", buf, 32 + 2 * 5) == (5000, 6000, 7000)  # row 1, x 0..2
    back = P.decode_depth(buf)
    assert (back.seq, back.t, back.scale, back.flags) == (42, f.t, 0.001, P.DEPTH_SIMULATED)
    assert (back.width, back.height) == (5, 3) and back.depth.dtype == np.uint16
    np.testing.assert_array_equal(back.depth, f.depth)
    back.depth[0, 0] = 1  # a copy of its own, writable
    with pytest.raises(ValueError, match="uint16"):
        P.encode_depth(P.DepthFrame(1, 0.0, 0.001, f.depth.astype(np.float32)))
    with pytest.raises(ValueError, match="4096"):
        P.encode_depth(P.DepthFrame(1, 0.0, 0.001, np.zeros((1, 5000), np.uint16)))


def _with(buf, offset, fmt, value):
    return buf[:offset] + struct.pack(fmt, value) + buf[offset + struct.calcsize(fmt) :]


@pytest.mark.parametrize(
    "mutate,fault,match",
    [
        (lambda b: b[:-1], P.Fault.BAD_SIZE, "expected 62"),
        (lambda b: b + b"\0\0", P.Fault.BAD_SIZE, "expected 62"),
        (lambda b: b[:20], P.Fault.BAD_SIZE, "header"),
        (lambda b: b"", P.Fault.BAD_SIZE, "header"),
        (lambda b: bytes([2]) + b[1:], P.Fault.BAD_VERSION, "version 2"),
        (lambda b: b[:1] + bytes([P.MSG_STATE]) + b[2:], P.Fault.BAD_TYPE, "type 2"),
        (lambda b: _with(b, 20, "<H", 0), P.Fault.BAD_CAMERA, "0 x 3"),
        (lambda b: _with(b, 22, "<H", 5000), P.Fault.BAD_CAMERA, "5 x 5000"),
        (lambda b: _with(b, 20, "<H", 6), P.Fault.BAD_SIZE, "for 6 x 3"),
        (lambda b: _with(b, 12, "<d", float("nan")), P.Fault.NOT_FINITE, "t"),
        (lambda b: _with(b, 24, "<d", float("inf")), P.Fault.NOT_FINITE, "scale"),
        (lambda b: _with(b, 24, "<d", 0.0), P.Fault.BAD_CAMERA, "outside"),
        (lambda b: _with(b, 24, "<d", -0.001), P.Fault.BAD_CAMERA, "outside"),
        (lambda b: _with(b, 24, "<d", 1.0), P.Fault.BAD_CAMERA, "outside"),
    ],
)
def test_decode_depth_rejects(mutate, fault, match):
    buf = mutate(P.encode_depth(_depth_frame()))
    with pytest.raises(P.ProtocolError, match=match) as e:
        P.decode_depth(buf)
    assert e.value.fault == fault


def _camera_info(**kw):
    d = dict(name="front", width=848, height=480, fx=446.8, fy=446.8, cx=424.0, cy=240.0,
             pos=(0.0, 1.15, 0.5), quat=(0.1, -0.2, 0.7, 0.6), min_depth_m=0.28,
             max_depth_m=3.0, noise="d435")  # fmt: skip
    d.update(kw)
    return P.CameraInfo(**d)


def test_camera_info_round_trip_and_rejects():
    for info in (_camera_info(), _camera_info(noise=None), _camera_info(noise={"dropout": 0.1})):
        buf = P.encode_camera_info(info)
        assert json.loads(buf)["v"] == P.VERSION and json.loads(buf)["camera"] == "front"
        assert P.decode_camera_info(buf) == info
    good = json.loads(P.encode_camera_info(_camera_info()))

    def edit(**kw):
        d = {k: v for k, v in {**good, **kw}.items() if v is not ...}
        return json.dumps(d).encode()

    bad = [
        (b"not json", P.Fault.BAD_TYPE),
        (b"[1]", P.Fault.BAD_TYPE),
        (b" " * 5000, P.Fault.BAD_SIZE),
        (edit(v=2), P.Fault.BAD_VERSION),
        (edit(fx=...), P.Fault.BAD_TYPE),
        (edit(camera="a/b"), P.Fault.BAD_CAMERA),
        (edit(width=0), P.Fault.BAD_CAMERA),
        (edit(height=480.5), P.Fault.BAD_CAMERA),
        (edit(fx=-1.0), P.Fault.BAD_CAMERA),
        (edit(cy="240"), P.Fault.BAD_CAMERA),
        (edit(pos=[0.0, 1.0]), P.Fault.BAD_CAMERA),
        (edit(quat=[0, 0, 0, 0]), P.Fault.BAD_CAMERA),
        (edit(min_depth_m=3.0), P.Fault.BAD_CAMERA),
        (edit(noise=5), P.Fault.BAD_CAMERA),
        (edit(noise={"dropout": "many"}), P.Fault.BAD_CAMERA),
        (P.encode_camera_info(_camera_info()).replace(b"446.8", b"NaN", 1), P.Fault.NOT_FINITE),
    ]
    for buf, fault in bad:
        with pytest.raises(P.ProtocolError) as e:
            P.decode_camera_info(buf)
        assert e.value.fault == fault, buf


def test_camera_keys():
    assert P.camera_key("bicell", "front", "depth") == "bicell/camera/front/depth"
    assert P.camera_key("cell2", "back", "info") == "cell2/camera/back/info"
