"""BiCompoDiff selection: planning energies, guided annealed MCMC (Algorithm 1), filter, rank.

MODES: the method's configurations (full, ho, noebm, nomcmc); SELECTION_MODES adds `scene`,
the scene-aware selection (planner.selection.scene) that the planner uses by default;
CONFIGS adds the ReorientBot baseline. Every one returns a Selection of ranked ChosenTuples
(planner.handoff), what motion plans from."""

from planner.selection.energies import EnergyParams, EnergyWeights
from planner.selection.result import Selection
from planner.selection.sampler import (
    BASELINE,
    CONFIGS,
    MODES,
    SCENE,
    SELECTION_MODES,
    GuidedSampler,
    SamplerConfig,
    SceneConfig,
    default_attempts,
)
from planner.selection.select import Selector

__all__ = [
    "BASELINE",
    "CONFIGS",
    "default_attempts",
    "MODES",
    "SCENE",
    "SELECTION_MODES",
    "SceneConfig",
    "EnergyParams",
    "EnergyWeights",
    "GuidedSampler",
    "SamplerConfig",
    "Selection",
    "Selector",
]
