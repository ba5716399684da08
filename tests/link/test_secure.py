"""link.secure: secure configs (one-line errors), credentials files, the ACL in a real Zenoh
session (in process, loopback), TLS with a throwaway CA."""

import shutil
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from executor.procs import free_port
from link import protocol as P
from link.robot_side import ArmServer, run_realtime
from link.secure import (
    AuthError,
    SecureConfigError,
    load_secure,
    make_credentials,
    open_secure_session,
)
from tests.mocks.fake_arm import FakeArm

REPO = Path(__file__).resolve().parent.parent.parent


@pytest.fixture
def creds(tmp_path):
    c = make_credentials(tmp_path / "cred")
    (tmp_path / "robot.yaml").write_text(f"role: robot\nusers: {c['users']}\n")
    (tmp_path / "executor.yaml").write_text("role: executor\ncredentials: cred/executor.txt\n")
    (tmp_path / "viewer.yaml").write_text("role: viewer\ncredentials: cred/viewer.txt\n")
    return tmp_path


def test_credentials_are_private_and_configs_load(creds):
    for f in ("users.txt", "executor.txt", "viewer.txt"):
        assert stat.S_IMODE((creds / "cred" / f).stat().st_mode) == 0o600
    assert stat.S_IMODE((creds / "cred").stat().st_mode) == 0o700
    r = load_secure(creds / "robot.yaml", role="robot")
    e = load_secure(creds / "executor.yaml", role="executor")  # relative to the config
    assert r.users.name == "users.txt" and e.user == "executor" and len(e.password) >= 24
    assert "password" not in repr(e) or e.password not in repr(e)


@pytest.mark.parametrize(
    "body, text",
    [
        ("role: robot\n", "'users' must name a file"),
        ("role: admin\n", "role 'admin', expected one of robot, executor, viewer"),
        ("role: executor\ncredentials: nope.txt\n", "does not exist"),
        ("role: executor\ncredentials: loose.txt\n", "chmod 600"),
        ("role: executor\npasword: x\n", "unknown field 'pasword'"),
        ("role: viewer\nprefix: 'a/*'\ncredentials: cred/viewer.txt\n", "not a plain key prefix"),
        ("role: [\n", "not a readable YAML file"),
        ("role: executor\ncredentials: cred/users.txt\n", "expected one line 'user:password'"),
    ],
)
def test_an_unusable_config_is_one_clear_line(creds, body, text):
    (creds / "loose.txt").write_text("executor:pw\n")
    (creds / "loose.txt").chmod(0o644)
    cfg = creds / "bad.yaml"
    cfg.write_text(body)
    with pytest.raises(SecureConfigError) as e:
        load_secure(cfg)
    assert text in str(e.value) and "\n" not in str(e.value)


def test_a_config_of_another_role_is_refused(creds):
    with pytest.raises(SecureConfigError, match="role executor, but this command needs a robot"):
        load_secure(creds / "executor.yaml", role="robot")


def test_the_deploy_examples_name_their_role_and_files():
    import yaml

    for role in ("robot", "executor", "viewer"):
        d = yaml.safe_load((REPO / "deploy" / f"{role}.yaml").read_text())
        assert d["role"] == role and d["prefix"] == "bicell"
        assert ("users" if role == "robot" else "credentials") in d
        with pytest.raises(SecureConfigError, match="does not exist"):  # not on this machine
            load_secure(REPO / "deploy" / f"{role}.yaml")


def test_the_credentials_command(tmp_path):
    cmd = [sys.executable, "-m", "link.secure", "credentials", str(tmp_path / "c")]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and (tmp_path / "c" / "users.txt").is_file(), p.stderr
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "exists" in p.stderr and len(p.stderr.splitlines()) == 1


class _Robot:
    """One ArmServer on an authenticated listener, its realtime loop in a thread."""

    def __init__(self, sc, endpoint):
        self.session = open_secure_session(sc, listen=[endpoint])
        self.arm = FakeArm()
        lim = P.ur12e_limits()
        info = P.Info("left", "fake", ["j"] * 6, lim, "realtime")
        self.server = ArmServer(self.session, "left", self.arm, lim, info, setpoint_timeout=0.5)
        self.stop = threading.Event()
        args = ([self.server], lambda: None, self.stop)
        self.thread = threading.Thread(target=run_realtime, args=args, daemon=True)
        self.thread.start()

    def close(self):
        self.stop.set()
        self.thread.join(5)
        self.server.close()
        self.session.close()


def _stream(session, n, q, sid):
    pub = session.declare_publisher("bicell/left/servo", express=True)
    for k in range(1, n + 1):
        pub.put(P.encode_servo(P.Servo(sid, k, 0.002 * k, q, np.zeros(6))))
        time.sleep(0.002)
    pub.undeclare()


def _acl_round(robot_cfg, exec_cfg, view_cfg, endpoint):
    robot = _Robot(load_secure(robot_cfg), endpoint)
    sessions = []
    try:
        q = robot.arm.q.copy()
        v = open_secure_session(load_secure(view_cfg), connect=[endpoint])
        sessions.append(v)
        got = []
        keep = [
            v.declare_subscriber("bicell/left/state", lambda s: got.append(s.payload.to_bytes())),
            v.liveliness().declare_token("bicell/executor/alive"),
        ]
        _stream(v, 50, q, 9)
        time.sleep(0.2)
        assert got, "the viewer may watch"
        c = robot.server.counters
        assert c.received == 0 and not robot.server.executor_alive, "a viewer commanded"
        e = open_secure_session(load_secure(exec_cfg), connect=[endpoint])
        sessions.append(e)
        keep.append(e.liveliness().declare_token("bicell/executor/alive"))
        time.sleep(0.2)
        _stream(e, 50, q, 7)
        deadline = time.monotonic() + 5
        # every sent setpoint is in flight when _stream returns: wait for all of them
        while robot.server.counters.received < 50 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert robot.server.executor_alive and robot.server.session_id == 7
        assert c.received == 50 and c.applied > 0
    finally:
        for s in sessions:
            s.close()
        robot.close()


def test_the_acl_lets_the_executor_command_and_the_viewer_only_watch(creds):
    ep = f"tcp/127.0.0.1:{free_port()}"
    _acl_round(creds / "robot.yaml", creds / "executor.yaml", creds / "viewer.yaml", ep)


def test_wrong_password_fails_fast_with_one_line(creds):
    ep = f"tcp/127.0.0.1:{free_port()}"
    robot = _Robot(load_secure(creds / "robot.yaml"), ep)
    try:
        bad = creds / "bad.txt"
        bad.write_text("executor:not-the-password\n")
        bad.chmod(0o600)
        (creds / "bad.yaml").write_text("role: executor\ncredentials: bad.txt\n")
        t = time.monotonic()
        with pytest.raises(AuthError) as e:
            open_secure_session(
                load_secure(creds / "bad.yaml"), connect=[ep], connect_timeout_ms=1500
            )
        assert time.monotonic() - t < 5.0
        assert "\n" not in str(e.value) and "as 'executor'" in str(e.value)
    finally:
        robot.close()


@pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl to make a test CA")
def test_tls_with_authentication_and_the_acl(creds):
    d = creds / "tls"
    d.mkdir()

    def ssl(*a):
        subprocess.run(["openssl", *a], cwd=d, check=True, capture_output=True, timeout=60)

    key = ["-newkey", "rsa:2048", "-nodes", "-days", "2"]
    ssl("req", "-x509", *key, "-keyout", "ca.key", "-out", "ca.pem", "-subj", "/CN=test-ca")
    ssl("req", *key[:3], "-keyout", "robot.key", "-out", "robot.csr", "-subj", "/CN=robot")
    (d / "ext.cnf").write_text("subjectAltName=IP:127.0.0.1\n")
    sign = ["-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-days", "2"]
    ssl("x509", "-req", "-in", "robot.csr", *sign, "-out", "robot.pem", "-extfile", "ext.cnf")
    for role in ("robot", "executor", "viewer"):
        tls = (
            "tls:\n  certificate: tls/robot.pem\n  private_key: tls/robot.key\n"
            if role == "robot"
            else "tls:\n  root_ca_certificate: tls/ca.pem\n"
        )
        text = (creds / f"{role}.yaml").read_text()
        (creds / f"t{role}.yaml").write_text(text + tls)
    ep = f"tcp/127.0.0.1:{free_port()}"  # rewritten to tls/ by the configs
    _acl_round(creds / "trobot.yaml", creds / "texecutor.yaml", creds / "tviewer.yaml", ep)
