"""Depth cameras in the secure cell (link.secure's camera role, twin.depth_stream --secure):
a camera publisher connected to a secure twin (the robot side: authentication, the cell's
ACL, its audit log) reaches the executor and the viewer; the camera touches no arm key, and
nobody but the camera puts on camera keys (denied, one audit line each); bad camera configs
are one line and exit 2; mutual TLS needs the camera's own certificate. Real Zenoh sessions,
loopback (127.0.0.1, scouting off), every wait bounded."""

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from executor.procs import free_port, stop_process
from link import protocol as P
from link import secure as S
from link.secure import load_secure, make_certs, make_credentials, open_secure_session
from tests.twin.test_depth_stream import _assert_same
from twin import depth_stream
from twin.camera_section import DEFAULT_CAMERAS
from twin.depth_files import read_depth_set, write_depth_set
from twin.depth_stream import DepthPublisher, DepthStreamError, collect_depth, collect_frames

REPO = Path(__file__).resolve().parent.parent.parent
STREAM = [sys.executable, "-m", "twin.depth_stream"]
N_PUTS = 10  #: denied puts per hostile session


def _configs(folder: Path, users=("executor", "viewer", "camera"), tls: str = "") -> dict:
    cred = make_credentials(folder / "cred", users)
    out = {"robot": folder / "robot.yaml"}
    out["robot"].write_text(f"role: robot\nusers: {cred['users']}\n")
    for role in users:
        out[role] = folder / f"{role}.yaml"
        out[role].write_text(f"role: {role}\ncredentials: cred/{role}.txt\n")
    return out


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """Credentials and configs of a cell with a camera; a two-camera depth set."""
    folder = tmp_path_factory.mktemp("cell")
    cfg = _configs(folder)
    rng = np.random.default_rng(3)
    depths = [
        rng.uniform(0.4, 1.8, (c.height, c.width)).astype(np.float32) for c in DEFAULT_CAMERAS
    ]
    cfg["set"] = write_depth_set(folder / "set", DEFAULT_CAMERAS, depths)
    cfg["folder"] = folder
    return cfg


def _started(proc, log: Path, says: str, timeout: float = 30.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        text = log.read_text() if log.exists() else ""
        if says in text:
            return text.splitlines()[0]
        time.sleep(0.05)
    raise RuntimeError(f"did not start: {log.read_text() if log.exists() else ''!r}")


@pytest.fixture(scope="module")
def twin(cell):
    """`python -m twin serve cup --secure robot.yaml --audit ...`: the robot side."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    audit, log = cell["folder"] / "audit.log", cell["folder"] / "twin.log"
    cmd = [sys.executable, "-m", "twin", "serve", "cup", "--listen", ep, "--realtime",
           "--no-rt-priority", "--secure", str(cell["robot"]), "--audit", str(audit)]  # fmt: skip
    env = dict(os.environ, MUJOCO_GL="egl", PYTHONUNBUFFERED="1")
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        first = _started(proc, log, "twin serving")
        assert "user/password (executor, viewer, camera)" in first, first
        assert "camera publishes depth" in first, first
        yield {"endpoint": ep, "audit": audit, "log": log}
    finally:
        stop_process(proc)


@pytest.fixture(scope="module")
def publisher(cell, twin):
    """`publish --from-files SET --secure camera.yaml --connect TWIN` (5 Hz, 30 s at most)."""
    log = cell["folder"] / "publish.log"
    cmd = [*STREAM, "publish", "--from-files", str(cell["set"]), "--secure", str(cell["camera"]),
           "--connect", twin["endpoint"], "--rate", "5", "--count", "150"]  # fmt: skip
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=out, stderr=subprocess.STDOUT)
    try:
        first = _started(proc, log, "publishing")
        assert "user/password as 'camera'" in first and twin["endpoint"] in first, first
        yield proc
    finally:
        rc = stop_process(proc)
    assert rc == 0, log.read_text()


def _denied(audit: Path, zid: str, want: int, timeout: float = 10.0) -> list[str]:
    """The audit's acl-denied lines naming this peer (waits, bounded, for `want`). Zenoh's
    log may print an id without its leading zeros: compared without them."""
    z = zid.lstrip("0")[:6]
    deadline = time.monotonic() + timeout
    while True:
        text = audit.read_text() if audit.exists() else ""
        got = [
            x
            for x in text.splitlines()
            if x.split(" ")[1:2] == ["acl-denied"]
            and x.split("peer=", 1)[-1].split(" ", 1)[0].lstrip("0")[:6] == z
        ]
        if len(got) >= want or time.monotonic() > deadline:
            return got
        time.sleep(0.05)


def _raw_client(cfg: Path, endpoint: str):
    """A hand-built client with these credentials in Zenoh client mode: it sends every put
    to the robot side whether or not a subscriber there matches (a peer sends only where
    one does), so the ACL, not routing, is what stops it."""
    zc = load_secure(cfg).zenoh_config(connect=[endpoint], connect_timeout_ms=3000)
    zc.insert_json5("mode", json.dumps("client"))
    return zenoh.open(zc)


def test_camera_frames_reach_the_executor_and_the_viewer(cell, twin, publisher, tmp_path):
    ref = read_depth_set(cell["set"])
    out = tmp_path / "got"
    r = subprocess.run([*STREAM, "collect", "--out", str(out), "--secure", str(cell["executor"]),
                        "--connect", twin["endpoint"]], cwd=REPO, capture_output=True, text=True,
                       timeout=60)  # fmt: skip
    assert r.returncode == 0, r.stderr
    _assert_same(read_depth_set(out), ref)
    with open_secure_session(load_secure(cell["viewer"]), connect=[twin["endpoint"]]) as v:
        _assert_same(collect_depth(v, timeout=10), ref)


def test_a_camera_touches_no_arm_key(cell, twin, publisher):
    ep = twin["endpoint"]
    cam = open_secure_session(load_secure(cell["camera"]), connect=[ep])
    view = open_secure_session(load_secure(cell["viewer"]), connect=[ep])
    try:
        states = {"camera": [], "viewer": []}
        keep = [
            cam.declare_subscriber("bicell/left/state", lambda s: states["camera"].append(1)),
            view.declare_subscriber(
                "bicell/left/state",
                lambda s: states["viewer"].append(P.decode_state(s.payload.to_bytes())),
            ),
            cam.liveliness().declare_token("bicell/executor/alive"),
        ]
        time.sleep(0.3)
        q = np.zeros(6)
        for k in range(1, N_PUTS + 1):
            cam.put("bicell/left/servo", P.encode_servo(P.Servo(77, k, 0.002 * k, q, q)))
            time.sleep(0.005)
        cam.put("bicell/left/hold", P.encode_hold(0, "camera"))
        cam.put("bicell/left/gripper", b'{"v": 1, "id": 1, "cmd": "open", "session": 77}')
        assert not [r for r in cam.get("bicell/left/info", timeout=1.0) if r.ok is not None]
        assert [r for r in view.get("bicell/left/info", timeout=5.0) if r.ok is not None]
        denied = _denied(twin["audit"], str(cam.info.zid()), N_PUTS + 2)
        time.sleep(0.3)
        assert states["viewer"] and not states["camera"], "the camera got an arm's state"
        s = states["viewer"][-1]
        assert s.received == 0 and s.session == 0 and s.mode == P.Mode.IDLE, s
        # the servo puts, hold and gripper, the state subscription and the executor's token
        assert len(denied) >= N_PUTS + 2, denied
        for k in keep:
            k.undeclare()
    finally:
        cam.close()
        view.close()


def test_only_the_camera_publishes_on_camera_keys(cell, twin, publisher):
    ep = twin["endpoint"]
    view = open_secure_session(load_secure(cell["viewer"]), connect=[ep])
    peer = open_secure_session(load_secure(cell["executor"]), connect=[ep])
    raws = {who: _raw_client(cell[who], ep) for who in ("executor", "viewer")}
    seqs = []
    lock = threading.Lock()

    def on_depth(sample):
        with lock:
            seqs.append(P.decode_depth(sample.payload.to_bytes()).seq)

    try:
        sub = view.declare_subscriber("bicell/camera/*/depth", on_depth)
        fake_info = P.encode_camera_info(depth_stream.camera_info(DEFAULT_CAMERAS[0]))
        qs = [
            raws["executor"].declare_queryable(
                "bicell/camera/fake/info",
                lambda q: q.reply("bicell/camera/fake/info", fake_info),
            )
        ]
        forged = P.encode_depth(P.DepthFrame(999_999, 0.0, 0.001, np.zeros((480, 848), np.uint16)))
        time.sleep(0.3)
        for _ in range(N_PUTS):
            for s in (*raws.values(), peer):
                s.put("bicell/camera/front/depth", forged)
            time.sleep(0.01)
        for who, s in raws.items():
            assert len(_denied(twin["audit"], str(s.info.zid()), N_PUTS)) >= N_PUTS, who
        time.sleep(0.5)  # the publisher's frames (5 Hz) keep coming meanwhile
        with lock:
            got = list(seqs)
        assert got and 999_999 not in got, got[-5:]
        cams, _ = collect_frames(view, timeout=5)
        assert sorted(c.name for c in cams) == ["back", "front"]  # no 'fake' camera
        sub.undeclare()
        for q in qs:
            q.undeclare()
    finally:
        for s in (*raws.values(), peer, view):
            s.close()


def _one_line(capsys, argv, says: str, main=depth_stream.main):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.strip().count("\n") == 0, err
    assert says in err, err


def test_a_bad_camera_config_is_one_line_and_exit_2(cell, twin, tmp_path, capsys):
    ep = twin["endpoint"]
    pub = ["publish", "--from-files", str(cell["set"]), "--count", "1", "--connect", ep]
    col = ["collect", "--out", str(tmp_path / "x"), "--timeout", "1", "--connect", ep]
    wrong = tmp_path / "wrong.yaml"  # the camera role with the executor's password file
    wrong.write_text(f"role: camera\ncredentials: {cell['folder'] / 'cred' / 'executor.txt'}\n")
    (tmp_path / "none.yaml").write_text("role: camera\n")
    loose = tmp_path / "loose.txt"
    loose.write_text((cell["folder"] / "cred" / "camera.txt").read_text())
    loose.chmod(0o644)
    (tmp_path / "loose.yaml").write_text("role: camera\ncredentials: loose.txt\n")
    bad_pw = tmp_path / "badpw.txt"
    bad_pw.write_text("camera:not-the-password\n")
    bad_pw.chmod(0o600)
    (tmp_path / "badpw.yaml").write_text("role: camera\ncredentials: badpw.txt\n")
    for argv, says in [
        ([*pub, "--secure", str(wrong)], "user 'executor', but a camera config authenticates"),
        ([*pub, "--secure", str(tmp_path / "none.yaml")], "'credentials' must name a file"),
        ([*pub, "--secure", str(tmp_path / "loose.yaml")], "chmod 600"),
        ([*pub, "--secure", str(cell["executor"])], "role executor, but this command needs a "
         "camera config"),
        ([*col, "--secure", str(cell["camera"])], "role camera, but this command needs a "
         "executor or viewer config"),
        ([*pub[:-2], "--listen", ep, "--secure", str(cell["camera"])], "--listen with --secure"),
        ([*pub, "--prefix", "other", "--secure", str(cell["camera"])], "--prefix other but"),
    ]:  # fmt: skip
        _one_line(capsys, argv, says)
    t = time.monotonic()
    _one_line(capsys, [*pub, "--secure", str(tmp_path / "badpw.yaml")],
              "cannot open an authenticated session to tcp/127.0.0.1")  # fmt: skip
    assert time.monotonic() - t < 10
    deadline = time.monotonic() + 5
    while "auth-refused" not in twin["audit"].read_text() and time.monotonic() < deadline:
        time.sleep(0.05)
    refused = [x for x in twin["audit"].read_text().splitlines() if " auth-refused " in x]
    assert any(x.endswith("why=wrong password") for x in refused), refused
    assert not (tmp_path / "x").exists()
    # a robot whose users file has no camera line: check refuses the camera config
    alone = _configs(tmp_path / "nocam", users=("executor", "viewer"))
    assert load_secure(alone["robot"]).usernames == ("executor", "viewer")  # optional
    _one_line(capsys, ["check", str(alone["robot"]), str(cell["camera"])],
              "user 'camera' is not in", main=S.main)  # fmt: skip


def test_the_acl_names_the_camera_and_the_commands_make_its_files(tmp_path, capsys):
    acl = S.cell_acl("cell2", mutual=True)
    rules = {r["id"]: r for r in acl["rules"]}
    pol = {p["id"]: p for p in acl["policies"]}
    cam = pol["camera_policy"]
    assert cam["subjects"] == ["cameras"]
    assert {k for r in cam["rules"] for k in rules[r]["key_exprs"]} == {
        "cell2/camera/*/depth",
        "cell2/camera/*/info",
    }
    assert [r["messages"] for r in map(rules.get, cam["rules"]) if "ingress" in r["flows"]] == [
        ["put"],
        ["declare_queryable", "reply"],
    ]
    assert not set(cam["rules"]) & set(
        pol["executor_policy"]["rules"] + pol["viewer_policy"]["rules"]
    )
    subj = {s["id"]: s for s in acl["subjects"]}
    assert subj["cameras"] == {
        "id": "cameras",
        "usernames": ["camera"],
        "cert_common_names": ["camera"],
    }
    assert S.main(["credentials", str(tmp_path / "c"), "--camera"]) == 0
    assert S.main(["certs", str(tmp_path / "t"), "--camera-host", "10.0.0.7"]) == 0
    out = capsys.readouterr().out
    assert "camera: " in out and "camera.key: " in out
    assert load_secure(_write(tmp_path, "robot", f"users: {tmp_path}/c/users.txt")).usernames == (
        "executor",
        "viewer",
        "camera",
    )
    for f in ("camera.txt", "users.txt"):
        assert (tmp_path / "c" / f).stat().st_mode & 0o077 == 0
    from cryptography import x509

    c = x509.load_pem_x509_certificate((tmp_path / "t" / "camera.pem").read_bytes())
    assert c.subject.get_attributes_for_oid(x509.oid.NameOID.COMMON_NAME)[0].value == "camera"
    with pytest.raises(S.SecureConfigError, match="only a robot config listens"):
        load_secure(
            _write(tmp_path, "camera", f"credentials: {tmp_path}/c/camera.txt")
        ).zenoh_config(listen=["tcp/127.0.0.1:1"])


def _write(folder: Path, role: str, body: str, name: str | None = None) -> Path:
    p = folder / f"{name or role}.yaml"
    p.write_text(f"role: {role}\n{body}\n")
    return p


def test_under_mutual_tls_the_camera_needs_its_own_certificate(tmp_path):
    """The frames flow over mutual TLS with the camera's certificate; the camera's password
    with the viewer's certificate publishes nothing (the ACL's camera subject needs both)."""
    cfg = _configs(tmp_path)
    tls = make_certs(tmp_path / "tls", camera_hosts=S.DEFAULT_HOSTS)
    ca = f"  root_ca_certificate: {tls['ca.pem']}\n"

    def pair(who):
        return f"  certificate: {tls[who + '.pem']}\n  private_key: {tls[who + '.key']}\n"

    for role in ("robot", "executor", "camera"):
        text = (
            cfg[role].read_text()
            + "tls:\n"
            + (pair("robot") + ca if role == "robot" else ca + pair(role))
        )
        cfg[role].write_text(text + "  mutual: true\n")
    mixed = _write(tmp_path, "camera", cfg["camera"].read_text().split("\n", 1)[1].replace(
        "tls/camera.", "tls/viewer."), name="mixed")  # fmt: skip
    cams, depths = (
        DEFAULT_CAMERAS,
        [np.full((c.height, c.width), 0.9, np.float32) for c in DEFAULT_CAMERAS],
    )
    units = [np.round(z / 0.001).astype(np.uint16) for z in depths]
    ep = f"tcp/127.0.0.1:{free_port()}"
    robot = open_secure_session(load_secure(cfg["robot"]), listen=[ep])
    try:
        with open_secure_session(load_secure(cfg["executor"]), connect=[ep]) as ex:
            for cam_cfg, ok in ((mixed, False), (cfg["camera"], True)):
                with open_secure_session(load_secure(cam_cfg), connect=[ep]) as s:
                    assert s.info.zid() is not None
                    pub = DepthPublisher(s, "bicell", cams, units, 0.001)
                    stop = threading.Event()
                    t = threading.Thread(target=pub.run, args=(20.0, 100, stop), daemon=True)
                    t.start()
                    try:
                        if ok:
                            got, frames = collect_frames(ex, names=["front"], timeout=5)
                            assert np.array_equal(frames[0].depth, units[0])
                        else:
                            with pytest.raises(DepthStreamError, match="no camera answered"):
                                collect_frames(ex, timeout=1.0)
                    finally:
                        stop.set()
                        t.join(5)
                        pub.close()
    finally:
        robot.close()
