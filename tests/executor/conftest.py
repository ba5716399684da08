"""Fixtures for the execution layer (helpers in exec_helpers.py)."""

from pathlib import Path

import pytest

from tests.executor.exec_helpers import RawClient, TwinProcess

HERE = Path(__file__).resolve().parent


@pytest.fixture
def twin_lockstep():
    tp = TwinProcess(lockstep=True)
    yield tp
    tp.stop()


@pytest.fixture(scope="session")
def cup_plan_path(tmp_path_factory):
    """Left arm only: pick, carry 12 cm, place (short; for fault and determinism tests)."""
    from tests.executor.cup_plan import build_cup_plan

    path = tmp_path_factory.mktemp("plan") / "plan.json"
    build_cup_plan(path)
    return path


@pytest.fixture(scope="session")
def cup_handover_plan_path(tmp_path_factory):
    """The whole sequence on cup: pick, handover, regrasp, place on the task's target."""
    from tests.executor.cup_plan import build_cup_handover_plan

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
