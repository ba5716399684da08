"""Test stand-ins for the hardware: the ur_rtde fake, a Robotiq fake, a fake arm and clock,
the bridge harness and a secure cell on loopback (tests and the bridge benchmark use them)."""
