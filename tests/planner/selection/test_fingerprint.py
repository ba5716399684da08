"""The committed selection fingerprints (results/selection_fingerprint*.json, written by
`python -m benchmarks.fingerprint`) still hold: the same seed gives the same tuple, CF,
configurations and energies as when they were made. A change that alters a selection fails
here and has to regenerate the file, saying why."""

import json

import pytest

from benchmarks import REPO
from benchmarks.fingerprint import differences, run

RESULTS = REPO / "results"


@pytest.mark.parametrize(
    "key, file",
    [
        ("cup/scene/0", "selection_fingerprint.json"),
        ("t_brick/full/0", "selection_fingerprint_method.json"),
        ("cup/nomcmc/0", "selection_fingerprint_method.json"),
    ],
)
def test_a_selection_matches_its_committed_fingerprint(key, file):
    ref = json.loads((RESULTS / file).read_text())["entries"][key]
    name, mode, seed = key.split("/")
    new = run([name], [mode], int(seed), log=lambda _m: None)[key]
    assert differences(ref, new) == []


def test_differences_name_what_changed():
    a = {"feasible": True, "cf": 3, "roles": ["left", "right"], "tuples": 3, "reason": "",
         "key_poses": {"pk": [[1.0, 0.0]]}, "q": {"pk": [0.0] * 6}, "energies": {"smooth": 1.0},
         "mean_terms": {}}  # fmt: skip
    b = json.loads(json.dumps(a))
    assert differences(a, b) == []
    b["cf"], b["q"]["pk"][2] = 4, 1e-6
    assert differences(a, b) == ["cf 3 -> 4", "q.pk"]
