"""The wheel runs outside the checkout (issue 24 item 5): built from the project's source,
installed into a fresh virtual environment in a temporary folder, and `python -m executor sim
cup --lockstep` run there from a directory outside the checkout: it plans and executes `cup`
with the models, the cell config and the checkpoints that the wheel ships (link.resources).

Offline and without downloads: the wheel is built with the setuptools already installed
(`pip wheel --no-build-isolation --no-index`), installed without dependencies, and the fresh
environment reaches the dependencies of this one through a .pth file (its own site-packages
comes first, and this environment's editable install of the checkout is not loaded there:
a .pth file names folders, it does not run the .pth files inside them).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
#: top-level entries of the checkout that are not source (outputs, environments, history)
NOT_SOURCE = {".git", ".venv", "build", "dist", "runs", "results", "data", "docs"}
TIMEOUT_S = 300


def copy_source(dst: Path) -> Path:
    """The checkout's source (tracked or not, as a developer's build would see it) in dst,
    without its build folders: a stale build/lib must not supply files to the wheel."""

    def ignore(folder, names):
        top = Path(folder) == REPO
        return [
            n
            for n in names
            if (top and n in NOT_SOURCE)
            or n in ("__pycache__", ".pytest_cache", ".ruff_cache")
            or n.endswith(".egg-info")
        ]

    shutil.copytree(REPO, dst, ignore=ignore)
    return dst


def build_wheel(src: Path, out: Path) -> Path:
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation"]
    cmd += ["--no-index", "-q", "-w", str(out), str(src)]
    subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=TIMEOUT_S)
    [wheel] = out.glob("bicompodiff-*.whl")
    return wheel


def fresh_env(env_dir: Path, wheel: Path) -> Path:
    """A new virtual environment with the wheel installed; returns its python."""
    venv.EnvBuilder(with_pip=False, symlinks=True).create(env_dir)
    py = env_dir / "bin" / "python"
    site = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True, capture_output=True, text=True,
    ).stdout.strip()  # fmt: skip
    cmd = [sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q"]
    cmd += ["--target", site, str(wheel)]
    subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=TIMEOUT_S)
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (Path(site) / "bicompodiff_test_deps.pth").write_text("\n".join(sorted(deps)) + "\n")
    return py


def clean_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "BICELL_CELL")}
    env["MUJOCO_GL"] = env.get("MUJOCO_GL", "egl")
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


WHERE = """
import json, link.resources as r, executor, planner.grasp.prior as g, planner.kinematics as k
print(json.dumps({"executor": executor.__file__, "mjcf": str(r.MJCF_DIR),
                  "checkout": r.CHECKOUT and str(r.CHECKOUT), "cell": str(r.DEFAULT_CELL),
                  "prior": str(g.PRIOR_CKPT), "ik": str(k.DEFAULT_CHECKPOINT)}))
"""


@pytest.mark.slow
def test_the_wheel_plans_and_executes_cup_outside_the_checkout(tmp_path):
    wheel = build_wheel(copy_source(tmp_path / "src"), tmp_path / "dist")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"link", "twin", "planner", "executor", "calibration", "mjcf"}, tops
    assert "mjcf/tasks/suite/suite_easy_00.xml" in names  # the suite, found by name
    py = fresh_env(tmp_path / "env", wheel)
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = clean_env()

    # the project comes from the environment, its resources from the wheel's package data
    p = subprocess.run([str(py), "-c", WHERE], cwd=work, env=env, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-3000:]
    where = json.loads(p.stdout)
    env_dir = (tmp_path / "env").resolve()
    assert where["checkout"] is None, where
    for key in ("executor", "mjcf", "cell", "prior", "ik"):
        assert Path(where[key]).resolve().is_relative_to(env_dir), (key, where[key])
        assert Path(where[key]).exists(), (key, where[key])

    # `make sim TASK=cup FAST=1`, from the outside directory: runs/ is made there
    cmd = [str(py), "-m", "executor", "sim", "cup", "--lockstep", "--quiet"]
    p = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    [run] = (work / "runs").glob("cup-*")
    m = json.loads((run / "metrics.json").read_text())
    assert m["completed"] and m["exec_success"], m.get("reason")
    assert (run / "plan.json").is_file() and (run / "snapshots" / "place.png").is_file()
