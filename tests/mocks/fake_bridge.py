"""`python -m tests.mocks.fake_bridge ur --arm left ...` (from the repository root): the UR
bridge's command line with the ur_rtde fake injected (tests only; the bridge itself has no
option that loads a fake).

The fake is configured by FAKE_RTDE_CONFIG (see fake_rtde.FakeConfig). There is no robot to
pre-check, so the TCP pre-check is skipped unless `--rtde-port` is given.
"""

import sys

from executor.bridges import ur
from executor.bridges.__main__ import main
from tests.mocks import fake_rtde


def _precheck(host: str, port: int) -> None:
    if "--rtde-port" in sys.argv:
        ur.precheck(host, port)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], rtde=fake_rtde, precheck=_precheck))
