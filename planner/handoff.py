"""The hand-off from selection to motion: what a chosen tuple is, and the poses it implies.

Selection (every mode, and the ReorientBot baseline) returns ranked `ChosenTuple`s; motion
(planner.motion.sequence) plans from them. Both import this module and nothing of each
other, so the poses the filter checks (`pre_poses`, from one `MotionConfig`) are the poses
the motion visits, and the configurations it checked there are the ones motion plans from.

    ChosenTuple.key_poses   KeyPoses: PK, HO, RG, PL (world T_world_grasp)
    ChosenTuple.roles       Roles: the holding and the receiving arm
    ChosenTuple.q           pose -> (6,) of the arm that visits it (CONFIG_POSES), any subset
    ChosenTuple.G_pk, G_pl  the pick and place grasps in the object frame
    ChosenTuple.stages      a composite strategy's parts, in order (each a ChosenTuple with
                            its object's start and end poses in `objects`)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from planner.strategies import SCENE_STRATEGIES, STRATEGIES  # noqa: F401  (re-exported)
from twin.gripper import gripper_geometry

KEYS = ("pk", "ho", "rg", "pl")
HOLDING, RECEIVING = "holding", "receiving"
#: every configuration a chosen tuple can carry, in the order motion visits them, and whose
#: it is: prepick, pick (holding arm); handover (holding); pre-regrasp, regrasp (receiving);
#: pl (the key pose itself, the method's PL), pre-place and place (`place_clearance` above
#: PL, where the receiving arm lets go)
CONFIG_POSES: dict[str, str] = {
    "prepick": HOLDING,
    "pk": HOLDING,
    "ho": HOLDING,
    "prerg": RECEIVING,
    "rg": RECEIVING,
    "pl": RECEIVING,
    "preplace": RECEIVING,
    "place": RECEIVING,
}


class Roles(NamedTuple):
    """The arm that picks and hands over (holding) and the one that regrasps and places; a
    (holding, receiving) pair wherever a pair is expected."""

    holding: str
    receiving: str

    @classmethod
    def of(cls, r: Roles | Mapping | tuple | list) -> Roles:
        """From a Roles, a {"holding", "receiving"} mapping or a (holding, receiving) pair."""
        if isinstance(r, Roles):
            return r
        if isinstance(r, Mapping):
            return cls(str(r[HOLDING]), str(r[RECEIVING]))
        h, rc = r
        return cls(str(h), str(rc))

    def arm(self, pose: str) -> str:
        """The arm that visits `pose` (a CONFIG_POSES name)."""
        return self.holding if CONFIG_POSES[pose] == HOLDING else self.receiving

    def swapped(self) -> Roles:
        return Roles(self.receiving, self.holding)

    def as_dict(self) -> dict[str, str]:
        return {HOLDING: self.holding, RECEIVING: self.receiving}


@dataclass(frozen=True)
class KeyPoses:
    pk: np.ndarray  #: (4, 4) T_world_grasp, holding arm picks
    ho: np.ndarray | None  #: (4, 4) holding arm at the handover (None: no handover)
    rg: np.ndarray | None  #: (4, 4) receiving arm regrasps (None: no handover)
    pl: np.ndarray  #: (4, 4) receiving arm places

    def as_dict(self) -> dict[str, np.ndarray]:
        """The poses there are (a one-arm tuple has no HO and RG)."""
        return {k: getattr(self, k) for k in KEYS if getattr(self, k) is not None}

    @classmethod
    def of(cls, kp: KeyPoses | Mapping) -> KeyPoses:
        if isinstance(kp, KeyPoses):
            return kp
        return cls(**{k: None if kp.get(k) is None else np.array(kp[k], float) for k in KEYS})


#: the gripper's symmetry: its grasp frame turned a half turn about the approach axis (z)
#: is the same grasp (the fingers swap)
_HALF_TURN_Z = np.diag([-1.0, -1.0, 1.0, 1.0])


def same_grasp(G1: np.ndarray, G2: np.ndarray, pos_m: float = 0.01, deg: float = 15.0) -> bool:
    """Two object-frame grasps (4, 4) within pos_m of each other and deg of turn, the
    gripper's half-turn symmetry about its approach axis counted. Where along the closing
    axis (x) does not count: closing pads centre the object between them, so a grasp
    planned off centre and the same grasp measured once closed differ along it."""
    G1, G2 = np.asarray(G1, float), np.asarray(G2, float)
    dp, x = G1[:3, 3] - G2[:3, 3], G1[:3, 0]
    if np.linalg.norm(dp - (dp @ x) * x) > pos_m:
        return False
    cos = np.cos(np.radians(deg))
    for G in (G2, G2 @ _HALF_TURN_Z):
        if (np.trace(G1[:3, :3].T @ G[:3, :3]) - 1.0) / 2.0 >= cos:
            return True
    return False


@dataclass(frozen=True, eq=False)
class ChosenTuple:
    """One selected tuple, everything motion needs to plan it (frozen)."""

    key_poses: KeyPoses
    roles: Roles
    #: pose (CONFIG_POSES) -> (6,) [rad] of roles.arm(pose), the branch the filter checked;
    #: a pose missing here is solved by motion (and recorded as such in the plan)
    q: Mapping[str, np.ndarray] = field(default_factory=dict)
    G_pk: np.ndarray | None = None  #: (4, 4) pick grasp, object frame (T_object_grasp)
    G_pl: np.ndarray | None = None  #: (4, 4) place grasp, object frame
    confidence: tuple[float, float] = (float("nan"), float("nan"))  #: discriminator PK, PL
    #: the place passed without a free pre-place and retreat: motion moves into the place
    #: itself and leaves without the straight retreat
    direct_place: bool = False
    strategy: str = "handover"  #: one of STRATEGIES
    #: a composite strategy's parts in the order they run, each a plain tuple (no stages of
    #: its own) that starts and ends with both arms at home; empty: this tuple is one part.
    #: key_poses, roles, G_pk / G_pl and confidence of a composite are those of its first
    #: pick and its last place
    stages: tuple = ()
    #: (T_world_object at the start, at the end) of this tuple (4, 4) each; None: the
    #: task's initial and target poses (a stage of a composite names its own)
    objects: tuple | None = None
    #: grip stage ("pick", "regrasp", "repick") -> the object's pose in that grip's grasp
    #: frame (4, 4) as physics showed the grip leaves it (planner.settle); motion carries the
    #: object so from that grip on. Empty: where the gripper closes on it as planned
    settled: Mapping = field(default_factory=dict)

    def __post_init__(self):
        bad = set(self.q) - set(CONFIG_POSES)
        if bad:
            raise ValueError(f"unknown key configuration(s) {sorted(bad)}")
        if self.strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {', '.join(STRATEGIES)}, "
                             f"got '{self.strategy}'")  # fmt: skip
        object.__setattr__(self, "roles", Roles.of(self.roles))
        object.__setattr__(self, "key_poses", KeyPoses.of(self.key_poses))
        object.__setattr__(
            self, "q", {k: np.asarray(v, float).copy() for k, v in self.q.items() if v is not None}
        )
        object.__setattr__(self, "stages", tuple(self.stages))
        if any(s.stages for s in self.stages):
            raise ValueError("a stage of a composite tuple cannot have stages of its own")
        if self.objects is not None:
            T0, T1 = (np.asarray(T, float).reshape(4, 4).copy() for T in self.objects)
            object.__setattr__(self, "objects", (T0, T1))
        object.__setattr__(self, "settled", {str(k): np.asarray(v, float).reshape(4, 4).copy()
                                             for k, v in dict(self.settled).items()})  # fmt: skip

    @property
    def parts(self) -> tuple[ChosenTuple, ...]:
        """The tuples motion plans one after the other: the stages, else this one."""
        return self.stages or (self,)

    @property
    def intermediate(self) -> list[np.ndarray]:
        """The object's poses between the stages of a composite (T_world_object, (4, 4))."""
        return [s.objects[1] for s in self.stages[:-1]]

    @property
    def held_grasps(self) -> list[np.ndarray]:
        """The object-frame grasps (4, 4) the object is carried in, in order: each part's
        pick, and a handover's regrasp (which carries it to the place)."""
        out = []
        for p in self.parts:
            out.append(p.G_pk)
            if p.strategy != "direct" and p.G_pl is not None:
                out.append(p.G_pl)
        return [np.asarray(g, float) for g in out if g is not None]

    def signature(self) -> bytes:
        """What makes two tuples the same plan (strategy, roles, key poses, grasps, the
        checked configurations, each part's object poses), rounded to 1 mm and 0.001: two
        tuples with one signature plan and execute alike."""
        chunks = []
        for p in self.parts:
            chunks.append(f"{p.strategy}:{p.roles.holding}>{p.roles.receiving}".encode())
            arrays = [*p.key_poses.as_dict().values(), p.G_pk, p.G_pl, *p.q.values(),
                      *(p.objects or ()), *p.settled.values()]  # fmt: skip
            for a in arrays:
                if a is not None:
                    chunks.append(
                        np.round(np.asarray(a, float) * 1000.0).astype(np.int64).tobytes()
                    )
        return b"|".join(chunks)

    def config(self, pose: str) -> tuple[str, np.ndarray | None]:
        """(arm, its chosen configuration at `pose` or None)."""
        return self.roles.arm(pose), self.q.get(pose)

    def to_dict(self) -> dict:
        def arr(a):
            return None if a is None else np.asarray(a, float).tolist()

        return {
            "key_poses": {k: arr(v) for k, v in self.key_poses.as_dict().items()},
            "roles": self.roles.as_dict(),
            "q": {k: arr(v) for k, v in self.q.items()},
            "G_pk": arr(self.G_pk),
            "G_pl": arr(self.G_pl),
            "confidence": list(self.confidence),
            "direct_place": self.direct_place,
            "strategy": self.strategy,
            "stages": [s.to_dict() for s in self.stages],
            "objects": None if self.objects is None else [arr(T) for T in self.objects],
            "settled": {k: arr(v) for k, v in self.settled.items()},
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> ChosenTuple:
        def arr(a):
            return None if a is None else np.asarray(a, float)

        return cls(
            key_poses=KeyPoses.of(d["key_poses"]),
            roles=Roles.of(d["roles"]),
            q={k: arr(v) for k, v in d.get("q", {}).items()},
            G_pk=arr(d.get("G_pk")),
            G_pl=arr(d.get("G_pl")),
            confidence=tuple(float(c) for c in d.get("confidence", (np.nan, np.nan))),
            direct_place=bool(d.get("direct_place", False)),
            strategy=str(d.get("strategy", "handover")),
            stages=tuple(cls.from_dict(s) for s in d.get("stages", ())),
            objects=None if d.get("objects") is None else tuple(arr(T) for T in d["objects"]),
            settled={k: arr(v) for k, v in (d.get("settled") or {}).items()},
        )


#: the fast profile's (MotionConfig.fast) joint acceleration [rad/s^2], every joint: UR's
#: MoveIt configuration (Universal_Robots_ROS2_Driver, ur_moveit_config/config/joint_limits.yaml)
FAST_ACCEL = 5.0
#: ... its jerk [rad/s^3]: 0.1 s from rest to FAST_ACCEL (UR publishes no jerk limit; the
#: twin's servo tracks 25-800 rad/s^3 alike, mjcf/ur12e/README.md)
FAST_JERK = 50.0
FAST_CARTESIAN_SPEED = 0.5  #: [m/s] ... its tool speed on approaches, lifts and retreats
#: ... its held-object limit (MotionConfig.held_use_max): a held object loads its grip to at
#: most half of what the pads' friction holds (a safety factor of 2 on the twin's gripper
#: model, planner.grip: 2 x 100 N, mu 1.0, torsional friction 5 mm)
FAST_HELD_USE = 0.5


@dataclass
class MotionConfig:
    pregrasp_offset: float = 0.10  #: [m] back along the grasp z before pick/regrasp/place
    lift_height: float = 0.15  #: [m] straight up after the pick
    retreat_offset: float = 0.10  #: [m] back along the grasp z after a release
    open_width: float | None = None  #: [m] opening before grasps (None: full stroke)
    release_clearance: float = 0.02  #: [m] a release opens to the held width plus this
    pregrasp_clearance: float = 0.03  #: [m] before a grasp the gripper opens to its width + this
    place_clearance: float = 0.004  #: [m] the place approach stops this high above the target
    speed_scale: float | None = None  #: fraction of the planner's full speed (None: cell)
    accel_limits: np.ndarray | None = None  #: (6,) [rad/s^2] (None: cell)
    jerk_limits: np.ndarray | None = None  #: (6,) [rad/s^3] (None: cell)
    cartesian_speed: float | None = None  #: [m/s] TCP speed on approach/lift/retreat (None: cell)
    #: the path search's work per query in validity checks (not seconds: the result does
    #: not depend on the machine's load), the queries per free segment (RRT-Connect near the
    #: straight line and over the joint range, planner.motion.paths) and a wall-clock safety
    #: net per segment
    ompl_check_budget: int = 20000
    ompl_attempts: int = 4
    ompl_timeout_s: float = 10.0  #: [s]
    check_resolution: float = 0.01  #: [rad] dense check of planner segments and shortcuts
    parallel: bool = True  #: let both arms move together where that is collision-free
    line_tolerance: float = 0.005  #: [m] an approach may leave its straight line by this
    #: [m] ... and by this where the line cannot be tracked (a wrist singularity on it)
    singular_line_tolerance: float = 0.010
    direct: bool = True  #: pick -> handover and regrasp -> place as one free move when free
    lift_heights: tuple = (0.03, 0.06)  #: [m] shorter lifts tried before lift_height
    #: [m] when no lift is free (a ceiling or shelf over the object) the pick is extracted
    #: the way the gripper came in: raised this much off its support and backed off along
    #: the approach by pregrasp_offset (pre_poses()["extract"]), then planned to HO
    extract_lift: float = 0.01
    shortcut_iters: int = 40  #: random shortcuts after the greedy pass on planner paths
    #: other RG branches (nearest home first) tried when the path search finds no way from
    #: home to the pre-regrasp of the chosen one (a pocket behind the table edge, say); each is a
    #: fallback the plan records with its reason
    regrasp_alternatives: int = 2
    #: the batched sphere pre-check in front of the exact check on dense checks; off by
    #: default: on this cell's queries it rejected no state the exact check had to (what
    #: blocks paths here is held-object, finger and within-clearance contact), so it only
    #: added time (make motion-bench measures it)
    sphere_precheck: bool = False
    #: blended sequences (planner.motion.blend): consecutive motion phases with no gripper
    #: action between them merged into one jerk-limited trajectory through their waypoints
    #: (at rest only at the grips, the releases, and where a check needs a stop), where every
    #: 2 ms sample is free; off by default (the plans stay the rest-to-rest ones)
    blend: bool = False
    #: the held-object limit (planner.motion.held): a segment in which an arm holds the
    #: object is slowed down where the object's load on the grip (gravity and its
    #: acceleration against the pads' friction, planner.grip.held_load; 1: at the edge of
    #: slipping) exceeds this at a 2 ms sample; None: off (the default: its plans unchanged)
    held_use_max: float | None = None
    #: staggered moves (planner.motion.segments.Segments.parallel): two arms' moves that
    #: collide when they start together and were to run one after the other (the released
    #: arm going home while the other goes to the place, say) start the second one part way
    #: into the first instead (STAGGER_SHARES of its duration, the earliest whose every 2 ms
    #: sample of both arms together is free); off by default (its plans unchanged)
    stagger: bool = False
    #: a one-arm plan whose straight moves the idle arm's gripper at home blocks is planned
    #: again with the idle arm turned aside about its base (planner.motion.sequence
    #: IDLE_ASIDE_PAN) while the working arm goes to the pick, and back home while it returns;
    #: the shorter plan is kept. Off by default (its plans unchanged)
    idle_aside: bool = False
    #: the name of this motion configuration ("default", or a preset's: "fast"); a label
    #: only, recorded in the plan's segments (what a configuration does is in its fields)
    profile: str = "default"

    @classmethod
    def for_profile(cls, profile: str) -> MotionConfig | None:
        """The configuration of a command line's --profile (planner.strategies.PROFILES):
        None for "default" (the planner's own), the fast preset for "fast"."""
        if profile not in ("default", "fast"):
            raise ValueError(f"profile must be default or fast, got '{profile}'")
        return cls.fast() if profile == "fast" else None

    @classmethod
    def fast(cls, **over) -> MotionConfig:
        """The opt-in fast profile (issue 28; mjcf/ur12e/README.md and docs/motion.md give
        each figure's source): the joint accelerations of UR's own MoveIt configuration
        (Universal_Robots_ROS2_Driver, ur_moveit_config/config/joint_limits.yaml: 5.0 rad/s^2
        every joint; the robot has torque limits, not acceleration limits), jerk 50 rad/s^3
        (0.1 s from rest to that acceleration, as the default's 25-40 give for 2.5-4; the
        twin tracks any jerk from 25 to 800 rad/s^3 within 1.4 mrad, so it sets no bound), the
        tool at 0.5 m/s on approaches, lifts and retreats (twice URScript's movel default of
        0.25 m/s, a programming default, not a robot limit: each such segment still ends at
        rest at its grip or release, and keeps its line), blended sequences (`blend`),
        staggered moves (`stagger`), the idle arm aside in one-arm plans (`idle_aside`), and
        the held-object limit (`held_use_max`
        FAST_HELD_USE: a held object's load stays within half of what the grip holds). The
        velocity limits stay the cell's (the published joint speeds less 5 %). Fields given
        in `over` replace the preset's."""
        kw = dict(
            accel_limits=np.full(6, FAST_ACCEL),
            jerk_limits=np.full(6, FAST_JERK),
            cartesian_speed=FAST_CARTESIAN_SPEED,
            blend=True,
            held_use_max=FAST_HELD_USE,
            stagger=True,
            idle_aside=True,
            profile="fast",
        )
        return cls(**(kw | over))

    def same_as(self, other: MotionConfig) -> bool:
        """Field by field equality (array fields compared by value)."""
        for k in self.__dataclass_fields__:
            a, b = getattr(self, k), getattr(other, k)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if a is None or b is None or not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True


def held_width(T_grasp_object: np.ndarray, P_object: np.ndarray) -> float:
    """Pad opening [m] when closed on the object: the widest object point between the pads."""
    g = gripper_geometry()
    P = P_object @ T_grasp_object[:3, :3].T + T_grasp_object[:3, 3]
    hy, hz = g.pad_half_size[1], g.pad_half_size[2]
    inside = (np.abs(P[:, 1]) <= hy) & (np.abs(P[:, 2] - g.pad_center_z) <= hz)
    if not inside.any():
        return 0.0
    return float(min(g.stroke, 2 * np.abs(P[inside, 0]).max()))


def pregrasp_width(held_w: float, cfg: MotionConfig, stroke: float | None = None) -> float:
    """[m] the opening before a grasp whose held width is held_w: the motion opens to it
    before the pick and the regrasp; the selection filter checks the pre-poses with it."""
    stroke = gripper_geometry().stroke if stroke is None else stroke
    return float(min(stroke, held_w + cfg.pregrasp_clearance))


def release_widths(held_w: float, cfg: MotionConfig, stroke: float | None = None) -> list:
    """[m] the openings a release tries, widest first: held width + release_clearance, then
    narrower ones down to 2 mm past the held width (clear of the other gripper at the
    handover, of a bin wall at the place). The motion opens to the first that is free; the
    selection filter checks the same list."""
    stroke = gripper_geometry().stroke if stroke is None else stroke
    extra = (cfg.release_clearance, 0.015, 0.01, 0.007, 0.004, 0.002)
    return [float(min(stroke, held_w + e)) for e in extra]


def offset_pose(T: np.ndarray, back: float = 0.0, up: float = 0.0) -> np.ndarray:
    """T moved `back` [m] against its approach axis (-z) and `up` [m] along world z; works on
    one (4, 4) pose or a batch (..., 4, 4)."""
    out = np.array(T, dtype=float, copy=True)
    out[..., :3, 3] = out[..., :3, 3] - back * out[..., :3, 2]
    out[..., 2, 3] += up
    return out


def pre_poses(key: KeyPoses | dict, cfg: MotionConfig) -> dict[str, np.ndarray]:
    """The intermediate poses the sequence visits besides the four key poses, from one
    MotionConfig: the selection filter checks them and the motion plans through them, so both
    use this function. Works on single poses (4, 4) or batches (N, 4, 4).

    prepick / prerg: the grasp backed off along its approach; lift: the pick raised;
    extract: the pick backed off along its approach, just off its support; short_lifts: the
    pick raised by each of lift_heights (a list, highest first);
    ho_retreat: the holding gripper backed off after the handover (these three only with a
    handover: RG given); place: the place pose
    `place_clearance` above the target; preplace: from above, straight above it, from the
    side (a shelf), backed off along the approach just above the support.
    """
    k = key.as_dict() if isinstance(key, KeyPoses) else key
    pl = np.asarray(k["pl"], float)
    from_above = pl[..., 2, 2] < -0.5
    # from the side: backed off along the approach, and raised by what that back-off lowers
    # it where the approach points up (a gripper tilted up into a shelf: its pre-place would
    # be below the support, the object swept through the support's edge on the way in)
    rise = cfg.pregrasp_offset * np.maximum(pl[..., 2, 2], 0.0)[..., None]
    side = offset_pose(pl, back=cfg.pregrasp_offset, up=cfg.place_clearance)
    side[..., 2, 3:] += rise
    above = offset_pose(pl, up=cfg.pregrasp_offset)
    preplace = np.where(from_above[..., None, None], above, side)
    place = offset_pose(pl, up=cfg.place_clearance)
    pk, rg, ho = k["pk"], k.get("rg"), k.get("ho")
    handover = {} if rg is None else {
        "prerg": offset_pose(rg, back=cfg.pregrasp_offset),
        # halfway along the regrasp approach (the filter checks the line between the ends)
        "prerg_mid": offset_pose(rg, back=cfg.pregrasp_offset / 2),
        "ho_retreat": offset_pose(ho, back=cfg.retreat_offset),
    }  # fmt: skip
    return handover | {
        "prepick": offset_pose(pk, back=cfg.pregrasp_offset),
        "lift": offset_pose(pk, up=cfg.lift_height),
        "extract": offset_pose(pk, back=cfg.pregrasp_offset, up=cfg.extract_lift),
        # the shorter lifts, highest first: a list of poses (or batches)
        "short_lifts": [offset_pose(pk, up=h) for h in sorted(cfg.lift_heights, reverse=True)],
        "place": place,
        "preplace": preplace,
        "pl_retreat": offset_pose(place, back=cfg.retreat_offset),
    }
