"""The UR12e through ur_rtde 1.6.5: an `ArmBackend` for link.robot_side (the only importer
of ur_rtde, lazily, so the rest of the project and its tests run without the `[ur]` extra).

- `UrArm`: servoJ(q, speed, accel, time, lookahead, gain) with the six arguments passed
  positionally (the wheel rejects keywords), paced with initPeriod/waitPeriod at 500 Hz;
  hold = servoStop; state from RTDE receive (actual q, qd, TCP pose, controller timestamp,
  robot and safety mode, protective/emergency stop).
- `UrDryRun`: RTDE receive only (the control script is never uploaded, servoJ never
  called); the measured q echoes the last applied setpoint.

Connecting: `precheck` opens a plain TCP connection to the RTDE port with a 1 s timeout
first, because the RTDE constructors block for ~134 s with the GIL held when packets are
silently dropped (docs/libraries.md section 3). Every failure is a `ConnectError` with one
line that says what to check.
"""

from __future__ import annotations

import dataclasses
import datetime
import socket
import time
from dataclasses import dataclass

import numpy as np

from link.protocol import PERIOD_S
from link.robot_side import Reading

RTDE_PORT = 30004
#: RTDE safety modes that mean the robot is stopped (1 NORMAL, 2 REDUCED are fine)
STOPPED_SAFETY_MODES = {
    3: "protective stop",
    4: "recovery",
    5: "safeguard stop",
    6: "system emergency stop",
    7: "robot emergency stop",
    8: "violation",
    9: "fault",
    10: "validate joint id",
    11: "undefined safety mode",
    12: "automatic mode safeguard stop",
    13: "system three position enabling stop",
}
ROBOT_MODE_RUNNING = 7


class ConnectError(RuntimeError):
    """The robot (or its gripper) cannot be used; str() is one line for the user."""


@dataclass(frozen=True)
class ServoParams:
    lookahead: float = 0.1  #: [s] servoJ lookahead time, 0.03-0.2
    gain: float = 300.0  #: servoJ proportional gain, 100-2000
    period: float = PERIOD_S  #: [s] servoJ time = the loop period (500 Hz)
    stop_decel: float = 10.0  #: [rad/s^2] servoStop deceleration

    def check(self) -> None:
        if not 0.03 <= self.lookahead <= 0.2:
            raise ValueError(f"lookahead {self.lookahead} s outside [0.03, 0.2]")
        if not 100 <= self.gain <= 2000:
            raise ValueError(f"gain {self.gain} outside [100, 2000]")


def precheck(host: str, port: int = RTDE_PORT, timeout: float = 1.0) -> None:
    """Fail fast (ConnectError) unless something accepts a TCP connection at host:port."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except TimeoutError:
        raise ConnectError(
            f"robot {host} unreachable: no answer on RTDE port {port} within {timeout:.0f} s "
            "(check the cable, the IP and that this computer is on the robot's subnet)"
        ) from None
    except OSError as e:
        why = "connection refused" if isinstance(e, ConnectionRefusedError) else str(e)
        raise ConnectError(
            f"robot {host}: RTDE port {port} not open ({why}): is the controller booted and "
            "the IP right?"
        ) from None


def load_rtde(module=None):
    """(RTDEControlInterface, RTDEReceiveInterface) of ur_rtde or of a fake module."""
    if module is not None:
        return module.RTDEControlInterface, module.RTDEReceiveInterface
    try:
        import rtde_control
        import rtde_receive
    except ImportError:
        raise ConnectError(
            "ur_rtde is not installed: pip install -e '.[ur]' (ur-rtde 1.6.5)"
        ) from None
    return rtde_control.RTDEControlInterface, rtde_receive.RTDEReceiveInterface


def _explain(host: str, what: str, e: Exception) -> ConnectError:
    msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    low = msg.lower()
    if "remote" in low:
        hint = "switch the teach pendant to Remote Control (Settings > System > Remote Control)"
    elif "could not connect" in low or "refused" in low:
        hint = "RTDE refused the connection: is another RTDE client (or the ROS driver) running?"
    elif "timeout" in low or "timed out" in low:
        hint = "no answer from the controller"
    else:
        hint = "see the controller's log on the teach pendant"
    return ConnectError(f"robot {host}: {what} failed: {msg} ({hint})")


def _safety(rcv) -> tuple[int, int, bool]:
    """(safety mode, robot mode, stopped)."""
    safety, mode = int(rcv.getSafetyMode()), int(rcv.getRobotMode())
    stopped = safety in STOPPED_SAFETY_MODES or rcv.isProtectiveStopped()
    return safety, mode, bool(stopped or rcv.isEmergencyStopped())


class _Receiving:
    """RTDE receive state shared by the real and the dry-run backend."""

    def __init__(self, host: str, rcv_cls, gripper):
        self.host, self.grip_dev = host, gripper
        try:
            self.rcv = rcv_cls(host)
        except RuntimeError as e:
            raise _explain(host, "RTDE receive", e) from None
        self.tcp_pose = np.zeros(6)  #: [m, rad] x y z rx ry rz (axis-angle), base frame
        self.safety_mode, self.robot_mode = 1, ROBOT_MODE_RUNNING
        self.stop_reason = ""  #: why the robot reports stopped (empty: it does not)

    def _read_robot(self) -> tuple[float, np.ndarray, np.ndarray, bool]:
        r = self.rcv
        t = float(r.getTimestamp())
        q, qd = np.array(r.getActualQ(), float), np.array(r.getActualQd(), float)
        self.tcp_pose = np.array(r.getActualTCPPose(), float)
        self.safety_mode, self.robot_mode, stopped = _safety(r)
        if stopped:
            self.stop_reason = STOPPED_SAFETY_MODES.get(self.safety_mode, "emergency stop")
        return t, q, qd, stopped

    def refresh(self, r: Reading) -> Reading:
        """r after this period's commands: the gripper status of now (a command started this
        period shows MOVING, never the previous one's DONE)."""
        width, flags = self.grip_dev.status()
        return dataclasses.replace(r, gripper_width=width, gripper_flags=flags)

    def gripper_cmd(self, cmd) -> None:
        self.grip_dev.command(cmd)

    def _disconnect_rcv(self) -> None:
        try:
            self.rcv.disconnect()
        except Exception:  # noqa: BLE001 (best effort on shutdown)
            pass


class UrArm(_Receiving):
    """ArmBackend on a real UR12e (or the fake): servoJ at 500 Hz, servoStop to hold."""

    def __init__(self, host: str, params: ServoParams, gripper, rtde=None):
        params.check()
        ctl_cls, rcv_cls = load_rtde(rtde)
        super().__init__(host, rcv_cls, gripper)
        try:
            self.ctl = ctl_cls(host)
        except RuntimeError as e:
            self._disconnect_rcv()
            raise _explain(host, "RTDE control (script upload)", e) from None
        self.p = params
        self.streaming = False  #: servoJ called since the last servoStop
        self.servo_failures = 0  #: servoJ calls that returned False
        self.driver_error = ""  #: a servoJ was refused: reported as a robot stop
        self.dry_run = False

    # --- pacing -----------------------------------------------------------------------------
    def init_period(self):
        return self.ctl.initPeriod()

    def wait_period(self, t_cycle_start) -> None:
        self.ctl.waitPeriod(t_cycle_start)

    # --- ArmBackend -------------------------------------------------------------------------
    def read(self) -> Reading:
        t, q, qd, stopped = self._read_robot()
        if self.robot_mode != ROBOT_MODE_RUNNING and not stopped:
            stopped, self.stop_reason = True, f"robot mode {self.robot_mode} (not running)"
        if self.driver_error and not stopped:
            stopped, self.stop_reason = True, self.driver_error
        width, flags = self.grip_dev.status()
        return Reading(t, q, qd, width, flags, robot_stop=stopped)

    def servo(self, q: np.ndarray, qd: np.ndarray) -> None:
        p = self.p
        ok = self.ctl.servoJ([float(x) for x in q], 0.5, 0.5, p.period, p.lookahead, p.gain)
        self.streaming = True
        if ok is False:  # the control script is not running (stopped on the pendant, ...)
            self.servo_failures += 1
            self.driver_error = "servoJ refused: the ur_rtde control script is not running"

    def hold(self) -> None:
        self.ctl.servoStop(self.p.stop_decel)
        self.streaming = False

    def gripper(self, cmd) -> None:
        self.gripper_cmd(cmd)

    def begin_session(self) -> None:
        """Before a new session's first servoJ: re-upload the control script if a
        protective stop ended it."""
        if not self.ctl.isProgramRunning():
            self.ctl.reuploadScript()
        self.driver_error = ""

    def close(self) -> None:
        for f in (lambda: self.ctl.servoStop(self.p.stop_decel), self.ctl.stopScript):
            try:
                f()
            except Exception:  # noqa: BLE001 (best effort on shutdown)
                pass
        for h in (self.ctl, self.rcv):
            try:
                h.disconnect()
            except Exception:  # noqa: BLE001
                pass


class UrDryRun(_Receiving):
    """Dry run: reads the robot, never moves it; the state echoes the setpoints."""

    def __init__(self, host: str, gripper, rtde=None, period: float = PERIOD_S):
        _, rcv_cls = load_rtde(rtde)
        super().__init__(host, rcv_cls, gripper)
        self.period = period
        self.dry_run = True
        self.streaming = False
        self.servo_failures = 0
        _, self.q_echo, _, _ = self._read_robot()
        self.qd_echo = np.zeros(6)

    def init_period(self):
        return datetime.timedelta(seconds=time.monotonic())

    def wait_period(self, t_cycle_start) -> None:
        left = t_cycle_start.total_seconds() + self.period - time.monotonic()
        if left > 0:
            time.sleep(left)

    def refresh(self, r: Reading) -> Reading:
        """The echo of the setpoint applied this period, and the gripper status of now."""
        r = super().refresh(r)
        return dataclasses.replace(r, q=self.q_echo.copy(), qd=self.qd_echo.copy())

    def read(self) -> Reading:
        t, _, _, stopped = self._read_robot()
        width, flags = self.grip_dev.status()
        return Reading(t, self.q_echo.copy(), self.qd_echo.copy(), width, flags, stopped)

    def servo(self, q: np.ndarray, qd: np.ndarray) -> None:
        self.q_echo, self.qd_echo = np.array(q, float), np.array(qd, float)
        self.streaming = True

    def hold(self) -> None:
        self.qd_echo = np.zeros(6)
        self.streaming = False

    def gripper(self, cmd) -> None:
        self.gripper_cmd(cmd)

    def begin_session(self) -> None:
        pass

    def close(self) -> None:
        self._disconnect_rcv()
