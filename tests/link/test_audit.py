"""link.audit: the audit lines (file and rate-limited console, on a fake clock) and the
Zenoh log lines they are read from (eclipse-zenoh 1.10.2's wording, as the robot side's
tap receives them); end to end on a secure twin in tests/executor/test_faults.py."""

import io
import stat

from link import protocol as P
from link.arm_core import ArmCore
from link.audit import AuditLog, ZenohLogParser, utc
from tests.mocks.fake_arm import FakeArm, FakeClock


def test_every_line_goes_to_the_file_and_the_console_is_rate_limited(tmp_path):
    clock = FakeClock()
    out = io.StringIO()
    path = tmp_path / "audit.log"
    log = AuditLog(path, out, console_per_s=3, name="twin", clock=clock, wall=lambda: 0.25)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    for k in range(10):
        log.record("foreign", f"session {k}", "servo of session k while 7")
    log.drain()
    assert len(out.getvalue().splitlines()) == 3
    clock.t += 0.999  # still the same second: nothing more, nothing said yet
    log.record("hold", "session 7", "SETPOINT_TIMEOUT")
    log.drain()
    assert len(out.getvalue().splitlines()) == 3
    clock.t += 0.001  # a new second: what was left out, then the new lines
    log.record("hold", "session 8", "EXECUTOR_LOST")
    log.drain()
    lines = out.getvalue().splitlines()
    assert lines[3] == f"audit twin: 8 more audit lines in the last second (all in {path})"
    assert lines[4].startswith("audit twin: 1970-01-01T00:00:00.250Z hold peer=session 8")
    log.close()
    file_lines = path.read_text().splitlines()
    assert len(file_lines) == 12 and log.counts == {"foreign": 10, "hold": 2}
    assert (
        file_lines[0]
        == "1970-01-01T00:00:00.250Z foreign peer=session 0 why=servo of session k while 7"
    )


def test_utc_is_iso_to_the_millisecond():
    assert utc(1798154331.3746) == "2026-12-24T23:18:51.374Z"


ACC = "2026-12-21T23:18:49.637457Z DEBUG acc-0 ThreadId(05) "
LINES = [
    ACC + "zenoh_link_tcp::unicast: Accepted TCP connection on 127.0.0.1:17997: 127.0.0.1:58384",
    ACC + "zenoh_transport::unicast::establishment::accept: UsrPwd extension - Recv OpenSyn. "
    "Invalid password. at /root/usrpwd.rs:424.",
    ACC + "zenoh_link_tcp::unicast: Accepted TCP connection on 127.0.0.1:17997: 127.0.0.1:58390",
    ACC + "zenoh_transport::unicast::establishment::accept: UsrPwd extension - Recv OpenSyn. "
    "Invalid user. at /root/usrpwd.rs:418.",
    ACC + "zenoh_link_tcp::unicast: Accepted TCP connection on 127.0.0.1:17997: 127.0.0.1:58394",
    ACC + "zenoh_transport::unicast::establishment::accept: UsrPwd extension - Recv InitSyn. "
    "Expected extension. at /root/usrpwd.rs:380.",
    "2026-12-21T23:20:44.903684Z  WARN acc-0 ThreadId(05) zenoh_link_tls::unicast: peer sent no "
    "certificates. Hint: increase the system open file limit.",
    "2026-12-21T23:18:51.374618Z TRACE  rx-1 ThreadId(12) "
    "demux{zid=4f83dcc9b1017cb8c175157963c0bcf3 "
    "src=south:0:client/b638b655:2}: zenoh::net::routing::interceptor: Msg intercepted!",
    "2026-12-21T23:18:23.041902Z TRACE acc-0 ThreadId(05) zenoh::net::routing::interceptor: Msg "
    "intercepted!",  # the robot's own declaration withheld from a viewer: not a peer's act
]


def test_zenoh_log_lines_become_audit_lines():
    log = AuditLog(None, io.StringIO(), clock=FakeClock(), wall=lambda: 0.0)
    parser = ZenohLogParser(log)
    parser.peers["b638b65515386dea5496de178a671e3d"] = "tcp/127.0.0.1:46988"
    for ln in LINES:
        parser.line(f"\x1b[2m{ln}\x1b[0m\n")
    got = [x.split(" ", 1)[1] for x in log._q]
    assert got == [
        "auth-refused peer=tcp/127.0.0.1:58384 why=wrong password",
        "auth-refused peer=tcp/127.0.0.1:58390 why=unknown user",
        "auth-refused peer=tcp/127.0.0.1:58394 why=no credentials",
        "auth-refused peer=? (tls handshake) why=tls: peer sent no certificates",
        "acl-denied peer=b638b655 (tcp/127.0.0.1:46988) why=denied by the cell's ACL",
    ]


def test_the_robot_rules_report_drops_and_holds(clock):
    got = []
    core = ArmCore("left", FakeArm(), P.ur12e_limits(), clock=clock,
                   audit=lambda *a: got.append(a))  # fmt: skip
    q = core.backend.read().q
    core.handle_servo(P.encode_servo(P.Servo(7, 1, 0.002, q, q * 0)))
    core.handle_servo(P.encode_servo(P.Servo(9, 1, 0.002, q, q * 0)))
    core.handle_servo(b"\x01\x01junk")
    core.handle_hold(P.encode_hold(0, "operator"))
    assert got == [
        ("foreign", "session 9", "servo of session 9 while 7"),
        ("foreign", "?", got[1][2]),
        ("hold", "session 7", "hold command (operator)"),
    ]
    assert "not the owner's" in got[1][2]
