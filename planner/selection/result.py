"""What a selection run returns: ranked ChosenTuples (planner.handoff) and its accounting."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner.handoff import ChosenTuple
from twin.files import atomic_write


@dataclass
class Selection:
    """One selection run: its ranked tuples (best first) and what it lost where."""

    task: str
    mode: str
    seed: int
    settings: dict
    feasible: bool
    reason: str = ""  #: why no tuple survived (empty when feasible)
    #: the chosen tuple, then the next-best survivors (at most 9), each what motion plans from
    tuples: list[ChosenTuple] = field(default_factory=list)
    energies: dict = field(default_factory=dict)  #: the chosen tuple's terms
    composite: float = float("nan")
    cf: int = 0  #: collision-free (feasible) tuples among the N final candidates
    n: int = 0
    lost: dict = field(default_factory=dict)  #: filter stage -> tuples lost there
    mean_terms: dict = field(default_factory=dict)  #: batch means of every term
    timings: dict = field(default_factory=dict)  #: [s] context, sample, filter, rank, total
    #: mode `scene`: grasp counts per screening / exact stage (planner.selection.scene)
    screen: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)  #: mode-specific figures (the baseline's score)

    @property
    def best(self) -> ChosenTuple | None:
        return self.tuples[0] if self.tuples else None

    @property
    def confidence(self) -> dict:
        """Discriminator confidence of the chosen tuple's grasps {"pk", "pl"} (empty: none)."""
        if self.best is None:
            return {}
        return dict(zip(("pk", "pl"), (float(c) for c in self.best.confidence), strict=True))

    def summary(self) -> str:
        """One line: what was kept of how many, and the time it took."""
        t = self.timings
        parts = [f"{k.removesuffix('_s')} {t[k]:.2f} s" for k in ("sample_s", "filter_s")
                 if k in t]  # fmt: skip
        parts.append(f"total {t.get('total_s', float('nan')):.2f} s")
        setup = f" (+ setup {t['context_s']:.2f} s)" if "context_s" in t else ""
        return f"{self.mode}: CF {self.cf}/{self.n}; " + ", ".join(parts) + setup

    def plan_scores(self, rank: int) -> dict:
        """What a plan of the rank-th tuple records about its selection (Plan.scores)."""
        return {"confidence": self.confidence, "energies": self.energies,
                "composite": self.composite, "cf": self.cf, "n": self.n, "lost": self.lost,
                "tuple_rank": rank, "timings": self.timings, **self.extra}  # fmt: skip

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "tuples"}
        return d | {"tuples": [t.to_dict() for t in self.tuples]}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    def save(self, path: str | Path) -> Path:
        return atomic_write(path, self.to_json() + "\n")


def _norm(v: np.ndarray) -> np.ndarray:
    lo, hi = np.min(v), np.max(v)
    return np.zeros_like(v) if hi - lo < 1e-12 else (v - lo) / (hi - lo)
