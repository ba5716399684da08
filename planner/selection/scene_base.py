"""Shared pieces of the scene-aware selection (planner.selection.scene): its constants, the
pools of exact-feasible grasps, and the record of one tuple checked exactly."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from planner.handoff import ChosenTuple, KeyPoses, Roles
from planner.selection.filter import GraspCheck, l1

USES = ("pick", "place")
#: why a screened grasp was not good enough (counts `<use>_grasp_<key>`), for the reason line
GRASP_FAULTS = {
    "confidence": "have low confidence",
    "miss": "miss the object",
    "too_wide": "do not fit the gripper stroke",
    "sweep": "sweep a pad through the object",
    "friction": "slip (outside the friction cone)",
    "contact_area": "touch it with a sliver of a pad",
    "off_centre": "push it off centre",
    "collision": "put the gripper into it",
    "tilt": "meet its faces tilted",
}
#: coarse arm-link spheres: radius [m] on DH frames 2..5 (elbow, wrist 1-3) and midpoints
LINK_RADIUS = 0.045
#: [m] clearance the proposals are steered to keep from the scene SDF
SCREEN_MARGIN = 0.01
#: [m] surface-point spacing on the finger boxes for the closed-finger screen
FINGER_SPACING = 0.008
#: [m] point spacing on the whole gripper's boxes for the exact open-gripper screen
GRIPPER_SPACING = 0.01
#: [m] closed fingers deeper than this in a primitive fixture are rejected before pairing
#: (the exact check allows 0.5 mm); those within FINGER_MARGIN of one are checked last
FINGER_TOL = 0.001
FINGER_MARGIN = 0.002
#: [m] the two grippers closed on the object must keep this apart (the exact checker's
#: robot clearance) for a pick / place pair to be paired
GRIPPER_GAP = 0.003
#: [deg] the geometric candidates' closing axes within this of the surface normal (under the
#: max_pad_tilt_deg the labels allow: at 20 deg, 89 of 2000 on a cup passed the labels and the
#: tilt, at 8 deg 260)
GEOMETRIC_CONE_DEG = 8.0


def _np64(T: torch.Tensor) -> np.ndarray:
    from planner.kinematics.pose import orthonormal

    return orthonormal(T.detach().numpy())


@dataclass
class GraspPool:
    """Exact-feasible grasps of one use and arm: object-frame poses and their checks."""

    G: list = field(default_factory=list)  #: (4, 4) T_obj_grasp
    T: list = field(default_factory=list)  #: (4, 4) world
    conf: list = field(default_factory=list)
    check: list = field(default_factory=list)  #: GraspCheck


@dataclass
class Candidate:
    """One pick / place pair with a handover, as checked exactly (TupleFilter.tuple_check)."""

    roles: Roles
    pick: GraspCheck
    place: GraspCheck
    G_pk: np.ndarray  #: (4, 4) object-frame pick grasp
    G_pl: np.ndarray  #: (4, 4) object-frame place grasp
    pk: np.ndarray  #: (4, 4) world key poses
    pl: np.ndarray
    conf: tuple[float, float]  #: discriminator confidence of the pick and the place grasp
    ho: np.ndarray | None = None
    rg: np.ndarray | None = None
    ok: bool = False  #: every exact check passed
    q: dict = field(default_factory=dict)  #: pose -> (6,): the configurations checked
    terms: dict = field(default_factory=dict)  #: the method's energy terms of this tuple
    strategy: str = "handover"  #: planner.handoff.STRATEGIES
    #: (T_world_object at the pick, at the place) when not the task's (a composite's stage)
    objects: tuple | None = None
    stages: tuple = ()  #: a composite's parts (Candidates), in order
    #: the grip's stability margins (planner.selection.stability.tuple_margins: torque,
    #: friction, contact_area) of a tuple among the 10 ranked first, or of every ranked one
    #: when SceneConfig.w_stability ranks by them
    grip: dict = field(default_factory=dict)

    def chosen(self) -> ChosenTuple:
        """The hand-off to motion."""
        return ChosenTuple(KeyPoses(self.pk, self.ho, self.rg, self.pl), self.roles, self.q,
                           self.G_pk, self.G_pl, self.conf, self.place.direct,
                           self.strategy, tuple(s.chosen() for s in self.stages),
                           self.objects)  # fmt: skip


def tuple_travel(t: Candidate) -> float:
    """[rad] the joint travel the method's smoothness measures: PK -> HO + RG -> PL of a
    handover, PK -> PL of a one-arm tuple, the sum of its stages' of a composite."""
    if t.stages:
        return sum(tuple_travel(s) for s in t.stages)
    if t.strategy == "direct":
        return l1(t.q["pk"], t.q["pl"])
    return l1(t.q["pk"], t.q["ho"]) + l1(t.q["rg"], t.q["pl"])
