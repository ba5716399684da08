"""twin.files: atomic writes and the benchmark results files."""

import json
from pathlib import Path

import pytest

from twin.files import atomic_write, machine, write_results


def test_atomic_write_creates_and_replaces(tmp_path):
    p = tmp_path / "a" / "b" / "x.json"
    atomic_write(p, "one\n")
    assert p.read_text() == "one\n"
    atomic_write(p, b"two\n")
    assert p.read_bytes() == b"two\n"
    assert sorted(x.name for x in p.parent.iterdir()) == ["x.json"]


def test_failed_write_keeps_old_file_and_no_temp(tmp_path, monkeypatch):
    p = tmp_path / "x.txt"
    p.write_text("old")

    def boom(self, target):
        raise OSError("disk full")

    monkeypatch.setattr(Path, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        atomic_write(p, "new")
    monkeypatch.undo()
    assert p.read_text() == "old"
    assert [x.name for x in tmp_path.iterdir()] == ["x.txt"]


def test_write_results_pair(tmp_path):
    write_results(tmp_path / "r" / "demo_bench", {"rows": [{"name": "a", "x_s": 1.0}]}, "# d\n")
    doc = json.loads((tmp_path / "r" / "demo_bench.json").read_text())
    assert doc["rows"][0]["x_s"] == 1.0
    assert (tmp_path / "r" / "demo_bench.md").read_text() == "# d\n"
    m = machine("torch threads 1")
    assert "cores" in m and m.endswith("torch threads 1")


def test_atomic_save_torch_round_trip(tmp_path):
    import torch

    from twin.files import atomic_save_torch

    p = atomic_save_torch(tmp_path / "ck" / "m.pt", {"w": torch.arange(3.0), "meta": {"a": 1}})
    ck = torch.load(p, weights_only=False)
    assert torch.equal(ck["w"], torch.arange(3.0)) and ck["meta"] == {"a": 1}
    assert [x.name for x in p.parent.iterdir()] == ["m.pt"]
