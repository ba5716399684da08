"""Where the project's files are: the one module that knows.

- the MuJoCo models and task files: the `mjcf` package's data (mjcf/ur12e, mjcf/gripper,
  mjcf/cell with the default cell config cell.yaml, mjcf/tasks and the suite);
- the networks' checkpoints: the `checkpoints/` data folder of the planner package that
  owns them (planner.grasp, planner.kinematics), `checkpoints(package)`;
- where runs are written: the checkout's runs/ when the project runs from its checkout,
  else runs/ in the current directory (`runs_dir()`).

Everything is found with importlib.resources, so the same code works from the checkout
(an editable install) and from an installed wheel. The files are plain files on disk in both
(MuJoCo reads models by path), never inside a zip archive.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


class ResourceError(RuntimeError):
    """A resource package is not installed as plain files on disk."""


def package_dir(package: str) -> Path:
    """The folder of an installed regular package (it is imported to find it)."""
    where = files(package)
    if not isinstance(where, Path):
        raise ResourceError(f"package {package} is not installed as plain files ({where!r})")
    return where.resolve()


MJCF_DIR = package_dir("mjcf")  #: mjcf/: the models and task files
#: the folder that holds mjcf/: relative model paths in a cell config ("mjcf/gripper/...")
#: are read against it
RESOURCE_ROOT = MJCF_DIR.parent
UR12E_XML = MJCF_DIR / "ur12e" / "ur12e.xml"  #: the arm, defined once (link.robot reads it)
GRIPPER_XML = MJCF_DIR / "gripper" / "gripper.xml"
CELL_XML = MJCF_DIR / "cell" / "cell.xml"  #: physics options, table, lights
DEFAULT_CELL = MJCF_DIR / "cell" / "cell.yaml"  #: the cell config unless $BICELL_CELL says
TASK_DIR = MJCF_DIR / "tasks"  #: the built-in tasks (cup, t_brick, bridge_brick)
SUITE_DIR = TASK_DIR / "suite"  #: the generated reorientation suite (python -m twin.suite)
#: the checkout this runs from (the folder with pyproject.toml beside mjcf/), or None when
#: the project is installed from a wheel
CHECKOUT: Path | None = RESOURCE_ROOT if (RESOURCE_ROOT / "pyproject.toml").is_file() else None


def resource_path(rel: str | Path) -> Path:
    """A path written relative to the project's root, as a cell config names its gripper
    model (mjcf/gripper/gripper.xml); an absolute path is returned as it is."""
    return RESOURCE_ROOT / rel


def checkpoints(package: str) -> Path:
    """The checkpoint folder shipped with `package` (planner.grasp, planner.kinematics)."""
    return package_dir(package) / "checkpoints"


def work_dir() -> Path:
    """The checkout when running from it, else the current directory: what runs/ (and the
    repository-only outputs, data caches and pictures) are relative to."""
    return CHECKOUT if CHECKOUT is not None else Path.cwd()


def runs_dir() -> Path:
    """Where a run folder goes unless the user names one."""
    return work_dir() / "runs"
