"""link.robot_side end to end with a fake backend (what a UR bridge plugs in), over Zenoh
in-process on loopback: the plumbing, with generous time bounds (the rules themselves are
tested exactly on a fake clock in test_arm_core.py)."""

import threading
import time

import numpy as np

from link import protocol as P
from link.robot_side import ArmServer, Reading, run_realtime
from link.zenoh_cfg import open_session
from tests.executor.exec_helpers import RawClient, free_port


class FakeArm:
    """Records every call; the measured q follows the last setpoint at once."""

    def __init__(self):
        self.q = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
        self.calls = []  # ("servo", q) | ("hold",) | ("gripper", cmd)
        self.t = 0.0

    def read(self):
        return Reading(t=self.t, q=self.q.copy(), qd=np.zeros(6), gripper_width=0.1)

    def servo(self, q, qd):
        self.calls.append(("servo", q.copy()))
        self.q = q.copy()

    def hold(self):
        self.calls.append(("hold",))

    def gripper(self, cmd):
        self.calls.append(("gripper", cmd))


def test_bridge_style_loop_applies_newest_and_holds_on_timeout():
    ep = f"tcp/127.0.0.1:{free_port()}"
    session = open_session(listen=[ep])
    arm = FakeArm()
    lim = P.ur12e_limits()
    info = P.Info("left", "fake", ["j"] * 6, lim, "realtime")
    server = ArmServer(session, "left", arm, lim, info, setpoint_timeout=0.05)
    stop = threading.Event()

    def step():
        arm.t += 0.002

    loop = threading.Thread(target=run_realtime, args=([server], step, stop), daemon=True)
    loop.start()
    c = RawClient(ep)
    try:
        c.declare_executor()
        s0 = c.state("left")
        q = s0.q.copy()
        sent = []
        for k in range(1, 101):
            q[5] += 0.002
            c.servo("left", 5, k, s0.t + 0.002 * k, q)
            sent.append(q.copy())
            time.sleep(0.002)
        c.session.put("bicell/left/gripper", P.encode_gripper(P.GripperCommand(1, True, session=5)))
        assert c.wait(lambda: c.states["left"].mode == P.Mode.HOLD, 5.0)
        time.sleep(0.1)
        c.servo("left", 5, 200, s0.t + 0.4, q)  # after the hold: ignored
        time.sleep(0.1)
        kinds = [x[0] for x in arm.calls]
        assert kinds.count("hold") == 1 and "gripper" in kinds
        after = kinds[kinds.index("hold") + 1 :]
        assert "servo" not in after, "servo after hold"
        applied = [x[1] for x in arm.calls if x[0] == "servo"]
        assert len(applied) > 10
        np.testing.assert_array_equal(applied[-1], sent[-1])  # the newest was applied last
        w5 = [a[5] for a in applied]
        assert all(b > a for a, b in zip(w5, w5[1:], strict=False))  # in order, none twice
        s = c.state("left")
        assert s.faults & P.Fault.SETPOINT_TIMEOUT and s.applied_seq == 100
    finally:
        stop.set()
        loop.join(5)
        c.close()
        server.close()
        session.close()
