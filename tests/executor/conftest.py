"""Fixtures for the execution layer (helpers in exec_helpers.py)."""

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "twin"))  # grasp_scripts

from exec_helpers import RawClient, TwinProcess  # noqa: E402


@pytest.fixture
def twin_lockstep():
    tp = TwinProcess(lockstep=True)
    yield tp
    tp.stop()


@pytest.fixture(scope="session")
def cup_plan_path(tmp_path_factory):
    """Left arm only: pick, carry 12 cm, place (short; for fault and determinism tests)."""
    from cup_plan import build_cup_plan

    path = tmp_path_factory.mktemp("plan") / "plan.json"
    build_cup_plan(path)
    return path


@pytest.fixture(scope="session")
def cup_handover_plan_path(tmp_path_factory):
    """The whole sequence on cup: pick, handover, regrasp, place on the task's target."""
    from cup_plan import build_cup_handover_plan

    path = tmp_path_factory.mktemp("plan") / "handover.json"
    build_cup_handover_plan(path)
    return path


@pytest.fixture
def raw_client_factory():
    made = []

    def make(endpoint):
        c = RawClient(endpoint)
        made.append(c)
        return c

    yield make
    for c in made:
        c.close()
