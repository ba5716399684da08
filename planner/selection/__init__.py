"""BiCompoDiff selection: planning energies, guided annealed MCMC (Algorithm 1), filter, rank."""

from planner.selection.energies import EnergyParams, EnergyWeights
from planner.selection.sampler import MODES, GuidedSampler, SamplerConfig
from planner.selection.select import Selection, Selector, select

__all__ = [
    "MODES",
    "EnergyParams",
    "EnergyWeights",
    "GuidedSampler",
    "SamplerConfig",
    "Selection",
    "Selector",
    "select",
]
