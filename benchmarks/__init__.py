"""The benchmarks, the soak, the k-ablation, the paper table and the suite sweep.

Repository tools, not shipped in the wheel: run from the checkout as
`python -m benchmarks.<name>` (the make targets do: `make help`). They may use tests/mocks
(the bridge benchmark's ur_rtde and Robotiq fakes); the shipped packages import nothing here.
"""

from pathlib import Path

#: the checkout they run from: results/, runs/ and tests/ are here
REPO = Path(__file__).resolve().parent.parent
