"""Bridge command line (docs/bridge.md).

python -m executor.bridges ur --arm left --robot-ip IP [--listen ENDPOINT]
    [--gripper robotiq|none] [--dry-run] [--lookahead 0.1] [--gain 300] [--secure robot.yaml]

Exit codes: 0 stopped (Ctrl-C / SIGTERM), 1 the robot connection failed while serving,
2 bad arguments, 3 cannot connect (robot, RTDE, remote control, gripper, Zenoh endpoint).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time

EXIT_OK, EXIT_LOST, EXIT_USAGE, EXIT_CONNECT = 0, 1, 2, 3
BACKLOG = 25  #: setpoints applied in order after a hiccup (50 ms, as the twin), then skipped


def _parser() -> argparse.ArgumentParser:
    from link.zenoh_cfg import DEFAULT_ENDPOINT, DEFAULT_LEASE_MS

    p = argparse.ArgumentParser(
        prog="python -m executor.bridges", description=__doc__.split("\n")[0]
    )
    sub = p.add_subparsers(dest="robot", required=True)
    u = sub.add_parser("ur", help="a UR12e through ur_rtde (RTDE 500 Hz, servoJ)")
    u.add_argument("--arm", required=True, choices=("left", "right"), help="which arm this is")
    u.add_argument("--robot-ip", required=True, help="the UR controller's IP address")
    u.add_argument(
        "--listen", default=DEFAULT_ENDPOINT, help=f"Zenoh endpoint (default {DEFAULT_ENDPOINT})"
    )
    u.add_argument("--prefix", default="bicell", help="Zenoh key prefix (default bicell)")
    u.add_argument("--gripper", default="robotiq", choices=("robotiq", "none"))
    u.add_argument(
        "--gripper-port", type=int, default=None, help="Robotiq URCap socket (default 63352)"
    )
    u.add_argument("--gripper-stroke", type=float, default=0.14, help="[m] 2F-140: 0.14")
    u.add_argument("--dry-run", action="store_true", help="never move: state echoes setpoints")
    u.add_argument("--lookahead", type=float, default=0.1, help="[s] servoJ, 0.03-0.2")
    u.add_argument("--gain", type=float, default=300.0, help="servoJ gain, 100-2000")
    u.add_argument(
        "--setpoint-timeout",
        type=float,
        default=0.02,
        help="[s] hold when setpoints stop this long (default 0.02)",
    )
    u.add_argument("--lease-ms", type=int, default=DEFAULT_LEASE_MS, help="Zenoh lease [ms]")
    u.add_argument("--zenoh-config", default=None, help="Zenoh JSON5 file (auth, ACL)")
    u.add_argument(
        "--secure",
        default=None,
        metavar="CONFIG",
        help="robot-side secure config (YAML: users file, the cell's ACL; docs/deploy.md)",
    )
    u.add_argument(
        "--audit",
        default=None,
        metavar="PATH",
        help="with --secure: append the audit log (refused peers, drops, holds) here, mode "
        "0600 (default: audit-ARM.log beside stderr's file when stderr is one; the console "
        "gets it rate-limited either way; docs/deploy.md)",
    )
    u.add_argument(
        "--exit-with-parent", action="store_true", help="stop when the parent process dies"
    )
    u.add_argument(
        "--rtde-port", type=int, default=None, help="RTDE port for the TCP pre-check (30004)"
    )
    return p


def _err(msg: str) -> None:
    print(f"error: {msg}", file=sys.stderr, flush=True)


def _make_gripper(args, host: str):
    from executor.bridges.gripper import EchoGripper, NoGripper
    from executor.bridges.robotiq import URCAP_PORT, GripperError, RobotiqConfig, RobotiqGripper
    from executor.bridges.ur import ConnectError

    if args.dry_run:
        return EchoGripper(stroke=args.gripper_stroke)
    if args.gripper == "none":
        return NoGripper()
    try:
        cfg = RobotiqConfig(stroke=args.gripper_stroke)
        return RobotiqGripper(host, args.gripper_port or URCAP_PORT, cfg)
    except GripperError as e:
        raise ConnectError(str(e)) from None


def _connect(args, rtde=None, precheck=None):
    """(backend, gripper) or raises ConnectError. rtde: a module with ur_rtde's
    RTDEControlInterface / RTDEReceiveInterface (None: import ur_rtde); precheck: the TCP
    pre-check (None: `ur.precheck`)."""
    from executor.bridges import ur

    (precheck or ur.precheck)(args.robot_ip, args.rtde_port or ur.RTDE_PORT)
    ur.load_rtde(rtde)  # ur_rtde missing: say so before touching the gripper
    params = ur.ServoParams(lookahead=args.lookahead, gain=args.gain)
    gripper = _make_gripper(args, args.robot_ip)
    try:
        if args.dry_run:
            return ur.UrDryRun(args.robot_ip, gripper, rtde=rtde), gripper
        return ur.UrArm(args.robot_ip, params, gripper, rtde=rtde), gripper
    except Exception:
        gripper.close()
        raise


def _watch_parent(stop: threading.Event, ppid: int) -> None:
    while not stop.wait(0.25):
        if os.getppid() != ppid:
            print("bridge: parent process gone, stopping", file=sys.stderr, flush=True)
            stop.set()


def run_ur(args, rtde=None, precheck=None) -> int:
    """Serve one UR arm until stopped; rtde/precheck as in `_connect` (injected by callers
    that drive another RTDE implementation, e.g. the tests' fake)."""
    from executor.bridges.server import BridgeArmServer, serve
    from executor.bridges.ur import ConnectError, ServoParams
    from link import protocol as P
    from link.audit import RobotAudit, beside_console
    from link.robot import ur12e
    from link.secure import SecureConfigError, load_secure, open_secure_session
    from link.zenoh_cfg import open_session

    try:
        ServoParams(lookahead=args.lookahead, gain=args.gain).check()
    except ValueError as e:
        _err(str(e))
        return EXIT_USAGE
    secure = None
    if args.secure is not None:
        if args.zenoh_config is not None:
            _err("--secure and --zenoh-config exclude each other")
            return EXIT_USAGE
        try:
            secure = load_secure(args.secure, role="robot")
        except SecureConfigError as e:
            _err(str(e))
            return EXIT_USAGE
        if args.prefix not in ("bicell", secure.prefix):
            _err(f"--prefix {args.prefix} but {args.secure} says {secure.prefix}")
            return EXIT_USAGE
        args.prefix = secure.prefix
    elif args.audit is not None:
        _err("--audit needs --secure (the audit log is the secure cell's)")
        return EXIT_USAGE
    audit = None
    if secure is not None:
        try:
            path = args.audit or beside_console(f"audit-{args.arm}.log")
            audit = RobotAudit(path, name=f"bridge {args.arm}").start()
        except OSError as e:
            _err(f"cannot write the audit log {path}: {e.strerror}")
            return EXIT_USAGE
    t0 = time.monotonic()
    try:
        backend, gripper = _connect(args, rtde, precheck)
    except ConnectError as e:
        if audit is not None:
            audit.close()
        _err(str(e))
        return EXIT_CONNECT
    import zenoh

    try:
        if secure is not None:
            session = open_secure_session(secure, listen=[args.listen], lease_ms=args.lease_ms)
        else:
            session = open_session(
                listen=[args.listen], lease_ms=args.lease_ms, config_file=args.zenoh_config
            )
    except zenoh.ZError as e:
        backend.close()
        gripper.close()
        if audit is not None:
            audit.close()
        _err(f"cannot listen on {args.listen}: {str(e).splitlines()[0]}")
        return EXIT_CONNECT
    lim = P.ur12e_limits()
    mode = "dry run" if args.dry_run else "servoJ"
    info = P.Info(
        arm=args.arm,
        model=f"UR12e (ur_rtde bridge, {mode})",
        joint_names=list(ur12e().joint_names),
        limits=lim,
        clock="realtime",
        gripper={"model": gripper.model, "stroke": gripper.stroke, "max_force": gripper.max_force},
        extra={
            "bridge": "ur",
            "robot_ip": args.robot_ip,
            "dry_run": args.dry_run,
            "lookahead_s": args.lookahead,
            "gain": args.gain,
            "setpoint_timeout_s": args.setpoint_timeout,
        },
    )
    server = BridgeArmServer(
        session,
        args.arm,
        backend,
        lim,
        info,
        prefix=args.prefix,
        setpoint_timeout=args.setpoint_timeout,
        gripper_stroke=gripper.stroke,
        gripper_max_force=gripper.max_force,
        max_backlog=BACKLOG,
        audit=audit.arm_hook(args.arm) if audit is not None else None,
    )
    if audit is not None:
        audit.attach(session)
    diag = session.declare_publisher(P.key(args.prefix, args.arm, "ur"))
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    if args.exit_with_parent:
        threading.Thread(target=_watch_parent, args=(stop, os.getppid()), daemon=True).start()
    if secure is not None:
        mode += ", authenticated"
    where = secure.endpoint(args.listen) if secure is not None else args.listen
    sec = secure.describe() if secure is not None else "no authentication, no acl"
    print(
        f"bridge ur {args.arm} ({mode}) robot {args.robot_ip} on {where} "
        f"prefix {args.prefix} (connected in {time.monotonic() - t0:.2f} s); {sec}",
        flush=True,
    )
    clock, rc = None, EXIT_OK
    try:
        clock = serve(server, diag, stop)
    except RuntimeError as e:  # ur_rtde lost the robot mid-run
        _err(f"robot {args.robot_ip}: {str(e).strip().splitlines()[0] if str(e) else e}")
        rc = EXIT_LOST
    finally:
        server.close()
        diag.undeclare()
        backend.close()
        gripper.close()
        session.close()
        if audit is not None:
            audit.close()
        c = server.counters
        holds = "; ".join(why for _, why in server.holds[-5:]) or "none"
        print(
            f"bridge {args.arm} stopped: received {c.received}, applied {c.applied}, "
            f"dropped {c.dropped}, clamped {server.clamped}, "
            f"overruns {clock.overruns if clock else 0}; holds: {holds}",
            file=sys.stderr,
            flush=True,
        )
    return rc


def main(argv=None, rtde=None, precheck=None) -> int:
    """The command line; rtde/precheck: see `_connect` (the command line never sets them)."""
    args = _parser().parse_args(argv)
    return run_ur(args, rtde, precheck)


if __name__ == "__main__":
    sys.exit(main())
