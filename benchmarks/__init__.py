"""The benchmarks, the soak, the k-ablation, the paper table and the suite sweep.

Repository tools, not shipped in the wheel: run from the checkout as
`python -m benchmarks.<name>` (the make targets do: `make help`). They may use tests/mocks
(the bridge benchmark's ur_rtde and Robotiq fakes); the shipped packages import nothing here.
"""

from pathlib import Path

#: the checkout they run from: results/, runs/ and tests/ are here
REPO = Path(__file__).resolve().parent.parent


def source_commit() -> str:
    """The source's git commit (+ "-dirty" when it has changes), or "" outside a checkout."""
    import subprocess

    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, text=True,
                             capture_output=True, timeout=10).stdout.strip()  # fmt: skip
        status = ["git", "status", "--porcelain", "-uno", "--", ".", ":!results"]
        dirty = subprocess.run(status, cwd=REPO, text=True, capture_output=True, timeout=10)
        dirty = dirty.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    return f"{rev}-dirty" if rev and dirty else rev
