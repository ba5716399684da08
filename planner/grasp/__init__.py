"""Grasp prior: procedural grasp data, a DDPM over 6-DoF grasps and a discriminator.

Public API (object frame of the given cloud; grasp frame of docs/frames.md §3):

- ``GraspPrior.load()``: ``.encode(P) -> CloudFeatures``, ``.eps(x_t, t, feats)``,
  ``.scheduler`` (alpha, alpha_bar, beta, sigma, timesteps), ``.sample(P, n, seed)``,
  ``.to_pose(x, feats)`` / ``.from_pose(T, feats)``.
- ``Discriminator.load()``: ``.score(P, T_obj_grasp) -> conf (B,) in [0, 1]``.
- ``sample_ranked(P, n, seed)``: sample 4 n, keep the n most confident (GraspGen-style).
"""

from .objects import GraspObject, from_trimesh_parts, make_object
from .prior import CloudFeatures, Discriminator, GraspPrior, sample_ranked
from .representation import D, flip_about_approach, from_pose, to_pose
from .scheduler import DDPMScheduler

__all__ = [
    "D",
    "CloudFeatures",
    "DDPMScheduler",
    "Discriminator",
    "GraspObject",
    "GraspPrior",
    "flip_about_approach",
    "from_pose",
    "from_trimesh_parts",
    "make_object",
    "sample_ranked",
    "to_pose",
]
