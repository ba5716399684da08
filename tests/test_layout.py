"""Where things live (issue 24 items 4 and 5): resources through link.resources, the test
helpers importable as the `tests` package (no module edits the import path), the benchmarks
outside the shipped packages."""

from __future__ import annotations

import ast
from pathlib import Path

from link import resources as R

REPO = Path(__file__).resolve().parent.parent
SHIPPED = ("link", "twin", "planner", "executor", "calibration", "mjcf")
#: every folder of Python modules in the repository
SOURCE = (*SHIPPED, "benchmarks", "tests")


def test_resources_are_the_checkouts_when_running_from_it():
    assert R.CHECKOUT == REPO.resolve()
    assert R.MJCF_DIR == (REPO / "mjcf").resolve()
    for f in (R.UR12E_XML, R.GRIPPER_XML, R.CELL_XML, R.DEFAULT_CELL, R.TASK_DIR / "cup.xml"):
        assert f.is_file(), f
    assert R.resource_path("mjcf/gripper/gripper.xml") == R.GRIPPER_XML
    assert (R.checkpoints("planner.grasp") / "grasp_prior.pt").is_file()
    assert (R.checkpoints("planner.kinematics") / "subnetik.pt").is_file()
    assert R.runs_dir() == REPO.resolve() / "runs"


def test_a_relative_task_path_reads_from_the_checkout(monkeypatch):
    """`make sim TASK=mjcf/tasks/suite/suite_easy_00.xml` (run in the checkout)."""
    from twin.task import load_task, resolve_task_path

    monkeypatch.chdir(REPO)
    rel = "mjcf/tasks/suite/suite_easy_00.xml"
    assert resolve_task_path(rel) == Path(rel)
    assert load_task(rel).name == "suite_easy_00"
    assert resolve_task_path("cup") == R.TASK_DIR / "cup.xml"


def edits_of_the_import_path(path: Path) -> list[str]:
    """The sys module's `path` attribute used anywhere in a module (insert, append, set)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    name = path.relative_to(REPO) if path.is_relative_to(REPO) else path.name
    return [
        f"{name}:{n.lineno}"
        for n in ast.walk(tree)
        if isinstance(n, ast.Attribute)
        and n.attr == "path"
        and isinstance(n.value, ast.Name)
        and n.value.id == "sys"
    ]


def test_no_module_edits_the_import_path():
    """tests/ is a package (pytest's pythonpath is the root), benchmarks import tests.mocks."""
    bad = [b for top in SOURCE for f in sorted((REPO / top).rglob("*.py"))
           for b in edits_of_the_import_path(f)]  # fmt: skip
    assert not bad, "\n".join(bad)
    assert (REPO / "link" / "__init__.py").is_file() and (REPO / "tests" / "__init__.py").is_file()


def test_the_checker_finds_an_import_path_edit(tmp_path):
    f = tmp_path / "probe.py"
    edit = "sys" + ".path.insert(0, 'x')"  # (split: the repository holds the text nowhere)
    f.write_text(f"import sys\n\ndef g():\n    {edit}\n")
    assert edits_of_the_import_path(f) == ["probe.py:4"]


def test_no_benchmark_module_is_left_in_the_shipped_packages():
    left = [str(f.relative_to(REPO)) for top in SHIPPED for f in (REPO / top).rglob("*.py")
            if f.stem in ("bench", "soak", "ablation") or f.stem.endswith("_bench")]  # fmt: skip
    assert not left, left
    assert not (REPO / "executor" / "bridge").exists()  # one bridge package: executor.bridges
