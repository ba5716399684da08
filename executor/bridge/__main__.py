"""`python -m executor.bridge ur --arm left --robot-ip IP ...` (see executor.bridges)."""

import sys

from executor.bridges.__main__ import main

if __name__ == "__main__":
    sys.exit(main())
