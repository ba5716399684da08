"""Robot bridges: the robot side of the protocol (docs/protocol.md) on real arms.

`ur.py` drives a UR12e through ur_rtde (the only importer of it, lazily; `pip install
-e '.[ur]'`), `robotiq.py` a Robotiq 2F through the URCap socket, `server.py` is the 500 Hz
loop on link.robot_side. Command line: `python -m executor.bridges ur ...` (docs/bridge.md).
"""
