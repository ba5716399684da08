"""Same input, same output: one plan executed twice in the twin's physics ends bit for bit in
the same place, and a selection made beside a CPU hog is the idle machine's (its budgets are
counted in work: batches and candidates, not seconds)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from benchmarks import REPO
from benchmarks.fingerprint import differences, run
from executor.replay import replay_plan
from planner.api import PlanConfig, plan


@pytest.fixture(scope="module")
def cup_plan():
    res = plan("cup", PlanConfig(seed=0))
    assert res.ok, res.reason
    return res.plan


def test_one_plan_executed_twice_ends_bit_for_bit_the_same(cup_plan):
    a, b = replay_plan(cup_plan), replay_plan(cup_plan)
    assert a.exec_success and b.exec_success, (a.note, b.note)
    assert np.array_equal(a.T_world_object, b.T_world_object)
    assert a.final_pos_err_m == b.final_pos_err_m and a.dropped == b.dropped


def test_a_selection_beside_a_cpu_hog_is_the_idle_ones():
    """Two busy processes on this 2-core machine (a bounded spin loop each: it stops by
    itself after 60 s) while the scene selection runs: the same tuple as the committed,
    idle-machine fingerprint."""
    spin = "import time\nt = time.time() + 60\nwhile time.time() < t:\n    pass\n"
    hogs = [subprocess.Popen([sys.executable, "-c", spin]) for _ in range(2)]
    try:
        new = run(["cup"], ["scene"], 0, log=lambda _m: None)["cup/scene/0"]
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    ref = json.loads((REPO / "results" / "selection_fingerprint.json").read_text())
    assert differences(ref["entries"]["cup/scene/0"], new) == []
