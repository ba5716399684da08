"""The dependency rules of docs/architecture.md ("Dependency direction"), checked on the
source with `ast` (imports inside functions included), and a check that the project's
modules import one another without a cycle.

Rules (the package on the left never imports those on the right):
- mjcf: all of them (models and task files; its package holds no code);
- link: twin, planner, executor, calibration (both ends of the network share it);
- twin: planner, executor, calibration;
- planner: executor, calibration;
- executor: calibration;
- a robot bridge (executor/bridges): twin, planner, calibration and the
  rest of executor (it builds on link and its own drivers only);
- calibration: nothing above it imports it (it may use twin, planner, executor and link);
- inside the planner: the learned models (planner.grasp, planner.kinematics) import no other
  part of it; planner.handoff imports neither selection nor motion; motion imports nothing
  of selection; selection uses only motion's collision checker and key-configuration solver
  (planner.motion.collision, planner.motion.keyconfig); planner.api, the pipeline, is
  imported by no planner module but the command line (planner/__main__.py);
- every shipped package: no module of tests/ or benchmarks/, and no edits of the import path;
- Rerun: imported only by planner/recording.py and executor/recording.py.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SHIPPED = ("mjcf", "link", "twin", "planner", "executor", "calibration")
#: folders of project modules that are not shipped (their modules still count for cycles)
UNSHIPPED = ("benchmarks",)

#: (package or module prefix, project prefixes it must not import, why)
RULES = [
    ("mjcf", ("link", "twin", "planner", "executor", "calibration"), "mjcf/ holds models only"),
    ("link", ("twin", "planner", "executor", "calibration"), "link imports none of the others"),
    ("twin", ("planner", "executor", "calibration"), "twin is below planner and executor"),
    ("planner", ("executor", "calibration"), "the planner never imports the executor"),
    ("executor", ("calibration",), "calibration is on top: nothing imports it"),
]
#: inside the planner: (module prefix, prefixes it must not import, allowed exceptions, why)
PLANNER_RULES = [
    ("planner.grasp", ("planner",), ("planner.grasp",), "a learned model imports no planner"),
    ("planner.kinematics", ("planner",), ("planner.kinematics",), "the same for the IK"),
    ("planner.handoff", ("planner.selection", "planner.motion", "planner.api"), (), "below both"),
    ("planner.motion", ("planner.selection", "planner.api"), (), "motion imports no selection"),
    (
        "planner.selection",
        ("planner.motion", "planner.api"),
        ("planner.motion.collision", "planner.motion.keyconfig"),
        "selection uses motion's collision checker and key-configuration solver only",
    ),
]
BRIDGES = ("executor.bridges",)  #: the real-robot bridge package
#: the only modules that import rerun
RERUN_MODULES = {"planner.recording", "executor.recording"}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


@cache
def project_modules() -> dict[str, Path]:
    """module name -> file, for every module of the shipped packages and of benchmarks/."""
    out = {}
    for top in SHIPPED + UNSHIPPED:
        for f in sorted((REPO / top).rglob("*.py")) if (REPO / top).is_dir() else ():
            out[module_name(f)] = f
    return out


@cache
def names_only_tests_answer() -> frozenset[str]:
    """Top-level names that only a module of tests/ would answer to (a test helper imported by
    its bare name, as tests/mocks/fake_rtde.py once was as `fake_rtde`)."""
    return frozenset(
        f.stem for f in (REPO / "tests").rglob("*.py") if f.stem not in ("__init__", "conftest")
    )


def raw_imports(path: Path) -> list[tuple[int, str]]:
    """(line, dotted name) of every import in a file, lazy ones included; `from a import b`
    gives `a.b` (a submodule or a name in a), relative imports resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    name = module_name(path) if path.is_relative_to(REPO) else path.stem
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
    return out


def resolve(dotted: str) -> str | None:
    """The project module an imported name lives in (the longest module prefix), or None."""
    parts = dotted.split(".")
    mods = project_modules()
    for n in range(len(parts), 0, -1):
        cand = ".".join(parts[:n])
        if cand in mods:
            return cand
    return None


@cache
def graph() -> dict[str, dict[str, int]]:
    """module -> {project module it imports: first line}."""
    g = {}
    for name, f in project_modules().items():
        edges = {}
        for line, dotted in raw_imports(f):
            target = resolve(dotted)
            if target is not None and target != name:
                edges.setdefault(target, line)
        g[name] = edges
    return g


def within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def rule_violations(source: str, banned: tuple[str, ...], allowed=()) -> list[str]:
    bad = []
    for name, edges in graph().items():
        if not within(name, source):
            continue
        for target, line in edges.items():
            if any(within(target, b) for b in banned) and not any(
                within(target, a) for a in allowed
            ):
                bad.append(f"{project_modules()[name].relative_to(REPO)}:{line} imports {target}")
    return sorted(bad)


@pytest.mark.parametrize("source, banned, why", RULES, ids=[r[0] for r in RULES])
def test_no_wrong_way_import(source, banned, why):
    assert (REPO / source).is_dir(), source
    bad = rule_violations(source, banned)
    assert not bad, f"{why} (docs/architecture.md):\n" + "\n".join(bad)


def test_a_bridge_imports_only_link():
    bad = []
    for bridge in BRIDGES:
        bad += rule_violations(
            bridge, ("twin", "planner", "calibration", "executor"), allowed=BRIDGES
        )
    assert any(within(m, BRIDGES[0]) for m in project_modules()), "no bridge package"
    assert not bad, "a real-robot bridge imports only link:\n" + "\n".join(bad)


@pytest.mark.parametrize(
    "source, banned, allowed, why", PLANNER_RULES, ids=[r[0] for r in PLANNER_RULES]
)
def test_planner_layers(source, banned, allowed, why):
    assert any(within(m, source) for m in project_modules()), source
    bad = rule_violations(source, banned, allowed=(source, *allowed))
    assert not bad, f"{why} (docs/architecture.md):\n" + "\n".join(bad)


def test_the_pipeline_is_the_planner_top():
    """planner.api is imported by no planner module but planner.__main__."""
    bad = [
        b
        for b in rule_violations("planner", ("planner.api", "planner.__main__"))
        if not b.startswith(("planner/api.py", "planner/__main__.py"))
    ]
    assert not bad, "\n".join(bad)


def test_calibration_is_on_top():
    """calibration may use twin, planner, executor and link; no shipped package imports it."""
    bad = [
        b
        for pkg in ("link", "twin", "planner", "executor")
        for b in rule_violations(pkg, ("calibration",))
    ]
    assert not bad, "\n".join(bad)
    used = {t.split(".")[0] for n, e in graph().items() if within(n, "calibration") for t in e}
    assert used - {"calibration"} <= {"twin", "planner", "executor", "link"}, used


def test_shipped_code_never_imports_tests_or_benchmarks():
    bad = []
    for name, f in project_modules().items():
        if name.split(".")[0] not in SHIPPED:
            continue
        tree = ast.parse(f.read_text(), filename=str(f))
        for line, dotted in raw_imports(f):
            top = dotted.split(".")[0]
            if top in ("tests", *UNSHIPPED) or (
                top in names_only_tests_answer() and resolve(dotted) is None
            ):
                bad.append(f"{f.relative_to(REPO)}:{line} imports {top}")
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and node.attr == "path"
                and isinstance(node.value, ast.Name)
                and node.value.id == "sys"
            ):
                bad.append(f"{f.relative_to(REPO)}:{node.lineno} edits the import path")
    bad = sorted(set(bad))
    assert not bad, "shipped code depends on tests/ or benchmarks/:\n" + "\n".join(bad)


def test_rerun_is_imported_by_the_recording_modules_only():
    bad = []
    for name, f in project_modules().items():
        if name.split(".")[0] not in SHIPPED or name in RERUN_MODULES:
            continue
        bad += [
            f"{f.relative_to(REPO)}:{line} imports {d}"
            for line, d in raw_imports(f)
            if d.split(".")[0] == "rerun"
        ]
    assert not bad, "Rerun calls belong in the recording modules:\n" + "\n".join(bad)


# --- import cycles ---------------------------------------------------------------------------


def cycles(g: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), sorted."""
    index, low, on, stack, out = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return sorted(out)


def describe(comp: list[str], g) -> str:
    lines = [f"  {a} -> {b} (line {g[a][b]})" for a in comp for b in g[a] if b in comp]
    return "cycle among " + ", ".join(comp) + ":\n" + "\n".join(lines)


#: Import cycles being removed elsewhere, each as the pair of modules that import each
#: other (directly or through others). Each is an xfail(strict) case below: once the cycle is
#: gone the case XPASSes and fails, so the entry must go.
KNOWN_CYCLES: list[tuple[str, str, str]] = []


def without_known(g):
    """The graph without the edges of the known cycles (both directions)."""
    drop = {(a, b) for a, b, _ in KNOWN_CYCLES} | {(b, a) for a, b, _ in KNOWN_CYCLES}
    return {m: {t: n for t, n in e.items() if (m, t) not in drop} for m, e in g.items()}


def test_no_import_cycle():
    g = without_known(graph())
    found = cycles(g)
    assert not found, "\n".join(describe(c, g) for c in found)


@pytest.mark.parametrize(
    "a, b",
    [
        pytest.param(a, b, marks=pytest.mark.xfail(strict=True, reason=why), id=f"{a}<->{b}")
        for a, b, why in KNOWN_CYCLES
    ]
    or [pytest.param(None, None, marks=pytest.mark.skip(reason="no known cycle"))],
)
def test_known_cycle_is_gone(a, b):
    assert not any(a in c and b in c for c in cycles(graph())), f"{a} and {b} import each other"


def layer(name: str) -> str:
    """A module's subpackage (planner.motion.sequence -> planner.motion) or itself."""
    return ".".join(name.split(".")[:2])


def test_no_cycle_between_subpackages():
    """One level up: no subpackage imports another that imports it back (planner.motion does
    not import planner.api, which imports planner.motion)."""
    g = {}
    for a, edges in graph().items():
        if a.split(".")[0] not in SHIPPED:
            continue
        for b, line in edges.items():
            if layer(a) != layer(b):
                g.setdefault(layer(a), {}).setdefault(layer(b), line)
    found = [c for c in cycles(g) if not any(x in c and y in c for x, y, _ in KNOWN_CYCLES)]
    witnesses = [
        f"  {a} -> {b}"
        for c in found
        for a, edges in graph().items()
        for b in edges
        if layer(a) in c and layer(b) in c and layer(a) != layer(b)
    ]
    assert not found, f"subpackages importing each other {found}:\n" + "\n".join(witnesses)


def test_the_checker_catches_a_wrong_way_import(tmp_path):
    """The rules can fail: a lazy import inside a function is found too."""
    f = tmp_path / "x.py"
    f.write_text(
        "import numpy\n\ndef g():\n    from twin.cell import ARMS\n    import planner.plan\n"
    )
    assert [resolve(d) for _, d in raw_imports(f)] == [None, "twin.cell", "planner.plan"]


def test_the_checker_finds_a_cycle():
    g = {"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3}, "d": {"a": 4}}
    assert cycles(g) == [["a", "b", "c"]]
    assert cycles({"a": {"b": 1}, "b": {}}) == []
