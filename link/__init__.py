"""The lowest layer: the executor <-> robot protocol, the robot side's loop, the UR12e
description, secure Zenoh sessions (link.secure) and their audit log (link.audit), and
where the project's resources are (link.resources).

It imports none of twin, planner, executor and calibration; they may import it.
"""
