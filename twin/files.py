"""Files written whole or not at all (temporary name beside the target, then rename), and
the results files of the benchmarks (docs/results.md)."""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path


def atomic_save_torch(path: str | Path, obj) -> Path:
    """torch.save(obj) to path atomically (serialised in memory, then atomic_write)."""
    import io

    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    return atomic_write(path, buf.getvalue())


def atomic_write(path: str | Path, data: bytes | str) -> Path:
    """Write data (bytes, or text as UTF-8) to path atomically; create parent folders.

    A reader sees the old file or the new one, never a partial write; a failed write leaves
    no temporary file behind.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def machine(extra: str = "") -> str:
    """'<cpu model>, <n> cores, Linux x86_64, CPython 3.11.x[, extra]' for results files."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    s = (
        f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.machine()}, "
        f"{platform.python_implementation()} {platform.python_version()}"
    )
    return f"{s}, {extra}" if extra else s


def write_results(stem: str | Path, payload: dict, md: str) -> None:
    """results/<name>.json and .md, each written atomically."""
    stem = Path(stem)
    atomic_write(stem.with_suffix(".json"), json.dumps(payload, indent=2) + "\n")
    atomic_write(stem.with_suffix(".md"), md)
