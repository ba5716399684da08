"""Depth images over Zenoh (twin.depth_stream): a publisher process serving a recorded depth
set, received in this process exactly as the files read; the collect command line writing a
set; a silent or a malformed camera refused in one line. Loopback only, every loop bounded."""

import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from link import protocol as P
from link.zenoh_cfg import open_session
from twin.camera_section import DEFAULT_CAMERAS
from twin.depth_files import read_depth_set, record, write_depth_set
from twin.depth_stream import (
    DepthPublisher,
    DepthStreamError,
    camera_from_info,
    camera_info,
    collect_depth,
    collect_frames,
    write_set_atomically,
)

STREAM = [sys.executable, "-m", "twin.depth_stream"]
FIELDS = ("name", "width", "height", "fx", "fy", "cx", "cy", "min_depth_m", "max_depth_m", "noise")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _endpoint() -> str:
    return f"tcp/127.0.0.1:{_free_port()}"


@pytest.fixture(scope="module")
def cup_set(tmp_path_factory):
    """The twin's two cameras looking at the cup, with their noise model, as files."""
    return record("cup", tmp_path_factory.mktemp("depth") / "cup")


@pytest.fixture(scope="module")
def publisher(cup_set):
    """`publish --from-files` in a process of its own, 5 Hz, at most 150 frames (30 s)."""
    ep = _endpoint()
    cmd = [*STREAM, "publish", "--from-files", str(cup_set), "--listen", ep]
    proc = subprocess.Popen([*cmd, "--rate", "5", "--count", "150"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 20.0)
        line = proc.stdout.readline() if ready else ""
        assert line.startswith("publishing"), (line, proc.poll())
        yield ep
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    assert proc.returncode == 0, proc.stderr.read()


def _assert_same(got, ref):
    """(cameras, depths) equal to read_depth_set's, camera by camera, whatever the order."""
    got = {c.name: (c, z) for c, z in zip(*got, strict=True)}
    assert sorted(got) == sorted(c.name for c in ref[0])
    for cam, z in zip(*ref, strict=True):
        c, g = got[cam.name]
        for f in FIELDS:
            assert getattr(c, f) == getattr(cam, f), (cam.name, f)
        assert np.array_equal(c.T_world_cam, cam.T_world_cam)
        assert g.dtype == np.float32 and np.array_equal(g, z), cam.name


def test_frames_received_are_the_files_exactly(cup_set, publisher):
    ref = read_depth_set(cup_set)
    with open_session(connect=[publisher], connect_timeout_ms=5000) as session:
        _assert_same(collect_depth(session, timeout=10), ref)  # found through */info
        cams, frames = collect_frames(session, names=["back", "front"], timeout=10)
        assert [c.name for c in cams] == ["back", "front"]
        assert all(f.scale == 0.001 and f.flags == 0 and f.seq >= 1 for f in frames)
        with pytest.raises(DepthStreamError, match="camera 'side' did not answer "
                           "bicell/camera/side/info within 1 s"):  # fmt: skip
            collect_depth(session, names=["front", "side"], timeout=1)
        with pytest.raises(DepthStreamError, match="no camera answered other/camera"):
            collect_depth(session, prefix="other", timeout=0.5)


def test_the_collect_command_line_writes_a_depth_set(cup_set, publisher, tmp_path):
    out = tmp_path / "got"
    r = subprocess.run([*STREAM, "collect", "--out", str(out), "--connect", publisher],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert f"wrote {out}" in r.stdout
    _assert_same(read_depth_set(out), read_depth_set(cup_set))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["got"]  # no temporary left


def test_no_publisher_is_one_line_and_exit_2(tmp_path):
    ep = _endpoint()
    t0 = time.monotonic()
    r = subprocess.run([*STREAM, "collect", "--out", str(tmp_path / "x"), "--connect", ep,
                        "--timeout", "1"], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and r.stderr.startswith("error: ")
    assert f"no camera publisher answered on {ep}" in r.stderr
    assert time.monotonic() - t0 < 20 and not (tmp_path / "x").exists()
    # a peer that is there but has no camera: the info query times out
    ep = _endpoint()
    with open_session(listen=[ep]), open_session(connect=[ep], connect_timeout_ms=5000) as s:
        with pytest.raises(DepthStreamError, match=r"no camera answered bicell/camera/\*/info "
                           "within 0.5 s"):  # fmt: skip
            collect_depth(s, timeout=0.5)


def test_bad_input_on_the_command_line_is_one_line_and_exit_2(tmp_path):
    for args, says in [
        (["publish", "--from-files", str(tmp_path / "none")], "none/cameras.yaml: no such file"),
        (["estimate", "nosuchtask"], "nosuchtask: no such task"),
    ]:
        r = subprocess.run([*STREAM, *args, "--count" if args[0] == "publish" else "--timeout",
                            "1"], capture_output=True, text=True, timeout=60)  # fmt: skip
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert r.stderr.strip().count("\n") == 0 and says in r.stderr, r.stderr


class _Camera:
    """A camera that answers its info and puts `payload` 20 times a second, 100 at most."""

    def __init__(self, session, cam, payload: bytes):
        k = P.camera_key(P.DEFAULT_PREFIX, cam.name, "info")
        info = P.encode_camera_info(camera_info(cam))
        self._q = session.declare_queryable(k, lambda q: q.reply(k, info))
        self._pub = session.declare_publisher(P.camera_key(P.DEFAULT_PREFIX, cam.name, "depth"))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(payload,), daemon=True)
        self._thread.start()

    def _run(self, payload):
        for _ in range(100):
            if self._stop.wait(0.05):
                break
            self._pub.put(payload)

    def close(self):
        self._stop.set()
        self._thread.join(5)
        self._q.undeclare()
        self._pub.undeclare()


@pytest.mark.parametrize(
    "payload, says",
    [
        (b"\x01\x03" + bytes(18), "bicell/camera/front/depth: malformed depth frame (depth: 20 "
         "bytes, shorter than its 32-byte header)"),
        (P.encode_depth(P.DepthFrame(1, 0.0, 0.001, np.zeros((16, 16), np.uint16))),
         "bicell/camera/front/depth: 16 x 16 px, its info says 848 x 480"),
        (P.encode_depth(P.DepthFrame(1, 0.0, 0.001, np.zeros((480, 848), np.uint16)))[:-2],
         "malformed depth frame (depth: 814110 bytes, expected 814112 for 848 x 480 px)"),
    ],
    ids=["short", "another-size", "truncated"],
)  # fmt: skip
def test_a_malformed_frame_is_refused_naming_its_key(payload, says):
    ep = _endpoint()
    with open_session(listen=[ep]) as cam_side:
        cam = _Camera(cam_side, DEFAULT_CAMERAS[0], payload)
        try:
            with open_session(connect=[ep], connect_timeout_ms=5000) as s:
                with pytest.raises(DepthStreamError) as e:
                    collect_depth(s, timeout=5)
        finally:
            cam.close()
    assert says in str(e.value) and "\n" not in str(e.value)


def test_camera_info_carries_the_cameras_fields():
    for cam in DEFAULT_CAMERAS:
        info = P.decode_camera_info(P.encode_camera_info(camera_info(cam)))
        assert info.noise == "d435"
        back = camera_from_info(info)
        for f in FIELDS:
            assert getattr(back, f) == pytest.approx(getattr(cam, f)), f
        assert np.allclose(back.T_world_cam, cam.T_world_cam, atol=1e-12)


def test_an_in_process_publisher_and_an_atomic_set(cup_set, tmp_path):
    """DepthPublisher's bounded run, and a set replaced whole or refused."""
    cams, depths = read_depth_set(cup_set)
    ep = _endpoint()
    units = [np.round(z / 0.001).astype(np.uint16) for z in depths]
    with open_session(listen=[ep]) as pub_side, open_session(connect=[ep]) as s:
        pub = DepthPublisher(pub_side, "cell2", cams, units, 0.001, P.DEPTH_SIMULATED)
        t = threading.Thread(target=pub.run, args=(20.0, 40), daemon=True)
        t.start()
        try:
            got_cams, frames = collect_frames(s, "cell2", ["front"], timeout=5)
        finally:
            t.join(5)
            pub.close()
        assert pub.seq == 40 and frames[0].flags == P.DEPTH_SIMULATED
        assert np.array_equal(frames[0].depth, units[0])
    out = write_depth_set(tmp_path / "set", cams[:1], depths[:1])
    write_set_atomically(out, cams, depths)  # replaces the one-camera set
    _assert_same(read_depth_set(out), (cams, depths))
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    with pytest.raises(ValueError, match="not a depth set; not replaced"):
        write_set_atomically(tmp_path / "other", cams, depths)
    assert sorted(os.listdir(tmp_path)) == ["other", "set"]
