"""link.secure: secure configs (one-line errors), credentials files, the ACL in a real Zenoh
session (in process, loopback), TLS with a throwaway CA."""

import dataclasses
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
        ("role: admin\n", "role 'admin', expected one of robot, executor, viewer, camera"),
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

    for role in ("robot", "executor", "viewer", "camera"):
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


def _certs(folder: Path) -> Path:
    """The CA and certificates from the command itself (python -m link.secure certs)."""
    cmd = [sys.executable, "-m", "link.secure", "certs", str(folder)]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    return folder


def _tls_configs(creds: Path, mutual: bool) -> dict[str, Path]:
    _certs(creds / "tls")
    m = "  mutual: true\n" if mutual else ""
    out = {}
    for role in ("robot", "executor", "viewer"):
        me = "robot" if role == "robot" else role
        own = f"  certificate: tls/{me}.pem\n  private_key: tls/{me}.key\n"
        if role == "robot":
            tls = own + ("  root_ca_certificate: tls/ca.pem\n" if mutual else "")
        else:
            tls = "  root_ca_certificate: tls/ca.pem\n" + (own if mutual else "")
        out[role] = creds / f"t{role}.yaml"
        out[role].write_text((creds / f"{role}.yaml").read_text() + "tls:\n" + tls + m)
    return out


def test_the_certs_command_makes_a_ca_and_certificates(tmp_path):
    from cryptography import x509

    d = _certs(tmp_path / "tls")
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    for f in ("ca.pem", "ca.key", "robot.pem", "robot.key", "executor.pem", "executor.key",
              "viewer.pem", "viewer.key"):  # fmt: skip
        assert stat.S_IMODE((d / f).stat().st_mode) == 0o600, f
    ca = x509.load_pem_x509_certificate((d / "ca.pem").read_bytes())
    robot = x509.load_pem_x509_certificate((d / "robot.pem").read_bytes())
    robot.verify_directly_issued_by(ca)
    san = robot.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert [str(ip) for ip in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
    assert san.get_values_for_type(x509.DNSName) == ["localhost"]
    cmd = [sys.executable, "-m", "link.secure", "certs", str(d)]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "exists" in p.stderr and len(p.stderr.splitlines()) == 1
    p = subprocess.run(cmd[:-1] + [str(tmp_path / "x"), "--robot-host", "a b"], cwd=REPO,
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert p.returncode == 2 and "'a b'" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.parametrize(
    "tls, text",
    [
        ("tls:\n", "'tls' is empty"),
        ("tls: {}\n", "'tls' is empty"),
        ("tls:\n  private_key: tls/robot.key\n", "tls needs certificate on the robot side"),
        ("tls:\n  certificate: tls/robot.pem\n  private_key: tls/robot.key\n  mutual: true\n",
         "tls needs root_ca_certificate on the robot side with mutual: true"),
        ("tls:\n  certificate: tls/robot.pem\n  private_key: tls/loose.key\n",
         "lets group or others read the private key: chmod 600"),
        ("tls:\n  certificate: tls/robot.pem\n  private_key: tls/robot.key\n  mutual: yes?\n",
         "tls mutual must be true or false"),
    ],
)  # fmt: skip
def test_a_tls_block_must_be_complete_or_absent(creds, tls, text):
    _certs(creds / "tls")
    loose = creds / "tls" / "loose.key"
    loose.write_text((creds / "tls" / "robot.key").read_text())
    loose.chmod(0o640)
    cfg = creds / "bad.yaml"
    cfg.write_text((creds / "robot.yaml").read_text() + tls)
    with pytest.raises(SecureConfigError) as e:
        load_secure(cfg)
    assert text in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_a_client_tls_block_needs_the_ca_and_its_own_pair_for_mutual(creds):
    _certs(creds / "tls")
    for tls, text in [
        ("tls:\n  certificate: tls/executor.pem\n  private_key: tls/executor.key\n",
         "tls needs root_ca_certificate on the executor side"),
        ("tls:\n  root_ca_certificate: tls/ca.pem\n  mutual: true\n",
         "tls needs certificate on the executor side with mutual: true"),
        ("tls:\n  root_ca_certificate: tls/ca.pem\n  certificate: tls/executor.pem\n",
         "certificate and private_key go together"),
    ]:  # fmt: skip
        cfg = creds / "bad.yaml"
        cfg.write_text((creds / "executor.yaml").read_text() + tls)
        with pytest.raises(SecureConfigError, match=text):
            load_secure(cfg)


def test_users_txt_holds_exactly_the_acl_users(creds):
    users = creds / "cred" / "users.txt"
    good = users.read_text()
    for extra, text in [
        ("mallory:secret-secret\n", "user 'mallory' is not one the cell's ACL names"),
        (good.splitlines()[0] + "\n", "user 'executor' is listed twice"),
        ("viewer\n", "is not 'user:password'"),
    ]:
        users.write_text(good + extra)
        with pytest.raises(SecureConfigError, match=text) as e:
            load_secure(creds / "robot.yaml")
        assert "\n" not in str(e.value)
    users.write_text(good)
    assert load_secure(creds / "robot.yaml").usernames == ("executor", "viewer")


def _check(*configs):
    cmd = [sys.executable, "-m", "link.secure", "check", *map(str, configs)]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)


def test_check_refuses_a_config_that_names_a_user_the_robot_lacks(creds):
    m = creds / "cred" / "mallory.txt"
    m.write_text("mallory:secret-secret\n")
    m.chmod(0o600)
    (creds / "mallory.yaml").write_text("role: executor\ncredentials: cred/mallory.txt\n")
    p = _check(creds / "mallory.yaml")
    assert p.returncode == 2 and "user 'mallory', but a executor config" in p.stderr, p.stderr
    users = creds / "cred" / "users.txt"
    users.write_text(users.read_text().splitlines()[0] + "\n")  # executor only
    p = _check(creds / "robot.yaml", creds / "executor.yaml", creds / "viewer.yaml")
    assert p.returncode == 2 and len(p.stderr.splitlines()) == 1, p.stderr
    assert "user 'viewer' is not in" in p.stderr and "Traceback" not in p.stderr
    p = _check(creds / "robot.yaml", creds / "executor.yaml")
    assert p.returncode == 0 and "user/password (executor)" in p.stdout, p.stderr
    assert "tcp (no tls: traffic in clear)" in p.stdout


def test_check_says_what_is_in_force_and_refuses_mismatched_tls(creds):
    t = _tls_configs(creds, mutual=True)
    p = _check(t["robot"], t["executor"], t["viewer"])
    assert p.returncode == 0, p.stderr
    assert (
        "tls (mutual, certificates of the cell's CA), user/password (executor, viewer), acl"
        in p.stdout
    )
    p = _check(t["robot"], creds / "executor.yaml")  # the executor without tls
    assert p.returncode == 2 and "tcp (no tls" in p.stderr and "runs tls" in p.stderr, p.stderr


def _mutual_round(creds):
    t = _tls_configs(creds, mutual=True)
    ep = f"tcp/127.0.0.1:{free_port()}"
    # a client that trusts the CA but has no certificate of its own: refused under mutual TLS
    plain = creds / "nocert.yaml"
    plain.write_text(
        (creds / "executor.yaml").read_text() + "tls:\n  root_ca_certificate: tls/ca.pem\n"
    )
    robot = _Robot(load_secure(t["robot"]), ep)
    try:
        with pytest.raises(AuthError):
            open_secure_session(load_secure(plain), connect=[ep], connect_timeout_ms=1000)
    finally:
        robot.close()
    _acl_round(t["robot"], t["executor"], t["viewer"], f"tcp/127.0.0.1:{free_port()}")


def test_mutual_tls_with_the_certs_command_authentication_and_the_acl(creds):
    _mutual_round(creds)


def test_tls_with_authentication_and_the_acl(creds):
    t = _tls_configs(creds, mutual=False)
    ep = f"tcp/127.0.0.1:{free_port()}"  # rewritten to tls/ by the configs
    _acl_round(t["robot"], t["executor"], t["viewer"], ep)


def test_the_documented_sequence_with_the_deploy_configs(tmp_path):
    """docs/deploy.md section 1 with deploy/*.yaml, /etc/bicell and ~/.config/bicell moved
    into tmp: credentials, certs (with the camera's, section 6), the copies, check of all
    four configs together."""
    robot_dir, home = tmp_path / "etc", tmp_path / "home"
    for cmd in (["credentials", str(robot_dir), "--camera"],
                ["certs", str(robot_dir / "tls"), "--camera"]):  # fmt: skip
        p = subprocess.run([sys.executable, "-m", "link.secure", *cmd], cwd=REPO,
                           capture_output=True, text=True, timeout=60)  # fmt: skip
        assert p.returncode == 0, p.stderr
    (home / "tls").mkdir(parents=True, mode=0o700)
    for f in ("executor.txt", "viewer.txt", "camera.txt"):
        shutil.copy2(robot_dir / f, home / f)
    for f in ("ca.pem", "executor.pem", "executor.key", "viewer.pem", "viewer.key",
              "camera.pem", "camera.key"):  # fmt: skip
        shutil.copy2(robot_dir / "tls" / f, home / "tls" / f)
    cfgs = []
    for role in ("robot", "executor", "viewer", "camera"):
        text = (REPO / "deploy" / f"{role}.yaml").read_text()
        text = text.replace("/etc/bicell", str(robot_dir)).replace("~/.config/bicell", str(home))
        cfgs.append(tmp_path / f"{role}.yaml")
        cfgs[-1].write_text(text)
    p = _check(*cfgs)
    assert p.returncode == 0, p.stderr
    assert p.stdout.count("tls (mutual, certificates of the cell's CA)") == 4, p.stdout
    assert "user/password (executor, viewer, camera)" in p.stdout


def test_under_mutual_tls_a_viewer_certificate_with_the_executor_password_commands_nothing(creds):
    """The ACL's executor subject needs the executor's certificate as well as its password."""
    t = _tls_configs(creds, mutual=True)
    mixed = creds / "mixed.yaml"
    mixed.write_text(t["executor"].read_text().replace("tls/executor.", "tls/viewer."))
    ep = f"tcp/127.0.0.1:{free_port()}"
    robot = _Robot(load_secure(t["robot"]), ep)
    try:
        s = open_secure_session(load_secure(mixed), connect=[ep])
        try:
            tok = s.liveliness().declare_token("bicell/executor/alive")
            _stream(s, 50, robot.arm.q.copy(), 7)
            time.sleep(0.3)
            assert robot.server.counters.received == 0 and not robot.server.executor_alive
            tok.undeclare()
        finally:
            s.close()
    finally:
        robot.close()


def test_check_cell_refuses_a_password_or_prefix_that_differs(creds):
    from link.secure import check_cell

    robot, exe = load_secure(creds / "robot.yaml"), load_secure(creds / "executor.yaml")
    assert check_cell([robot, exe]) == []
    wrong = dataclasses.replace(exe, password="not-the-password")
    assert check_cell([robot, wrong]) == [
        f"{exe.path}: the password of 'executor' differs from {robot.users}"
    ]
    other = dataclasses.replace(exe, prefix="cell2")
    assert check_cell([robot, other]) == [f"{exe.path}: prefix cell2, but {robot.path} says bicell"]


def test_certificates_are_valid_from_now_for_the_days_asked(tmp_path):
    import datetime

    from cryptography import x509

    from link.secure import make_certs

    now = datetime.datetime(2030, 1, 2, 3, 4, 5, tzinfo=datetime.UTC)
    made = make_certs(tmp_path / "tls", robot_hosts=["10.0.0.5", "robot-pc"], days=30, now=now)
    c = x509.load_pem_x509_certificate(made["robot.pem"].read_bytes())
    assert c.not_valid_before_utc == now - datetime.timedelta(minutes=5)
    assert c.not_valid_after_utc == now + datetime.timedelta(days=30)
    san = c.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert [str(x) for x in san.get_values_for_type(x509.IPAddress)] == ["10.0.0.5"]
    assert san.get_values_for_type(x509.DNSName) == ["robot-pc"]
    e = x509.load_pem_x509_certificate(made["executor.pem"].read_bytes())
    cn = e.subject.get_attributes_for_oid(x509.oid.NameOID.COMMON_NAME)[0].value
    eku = e.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert cn == "executor" and x509.oid.ExtendedKeyUsageOID.CLIENT_AUTH in eku
