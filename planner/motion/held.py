"""The held-object limit (`MotionConfig.held_limit`, on in the fast profile): a segment in
which an arm holds the object is slowed where its object would load the grip past a share
of what the pads hold.

The load at each 2 ms sample is planner.grip.held_load: the holding arm's grasp frame from
forward kinematics of the timed joints, the object's centre of mass acceleration and its
angular velocity and acceleration from finite differences, the pads' in-plane force against
their sliding friction 2 mu F and the moment about the closing axis against the patches'
torsional friction 2 F (mu_torsion + mu lever) (the twin's gripper: F 100 N, mu 1.0,
mu_torsion 5 mm; the patch and its lever from the object's geometry, planner.grasp.labels),
summed into one use (1: at the edge of slipping). A phase whose use exceeds
`held_use_max` at any sample is slowed down uniformly in time by the smallest factor k
that brings every sample within it (or within the use of the object held at rest, where
that alone is above: gravity cannot be timed away); a uniform slow-down keeps every joint
path (both arms' together) and divides speeds by k, accelerations, the object's inertial
load included, by k^2 and jerks by k^3, so the joints stay within their limits. The slowed
phase is resampled at 2 ms (a C2 cubic spline through its samples), and its samples are
checked again: the exact collision check in the phase's context, the joint limits, and the
use itself.
"""

from __future__ import annotations

import numpy as np

from planner.grip import GripModel, HeldObject, held_load
from planner.motion.collision import Held
from planner.plan import SAMPLE_DT, Phase

#: the largest slow-down of one phase the limit tries
K_MAX = 4.0


class HeldLimitError(RuntimeError):
    """No slow-down brings a held phase within the limit (its checks fail)."""


def object_inertia(scene) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass [kg], centre of mass (3,), inertia about it (3, 3)) of the task's object in its
    body frame, from the scene's model (what the twin simulates)."""
    import mujoco

    m, b = scene.model, scene.object_body
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, m.body_iquat[b])
    R = R.reshape(3, 3)
    return (float(m.body_mass[b]), np.array(m.body_ipos[b], float),
            R @ np.diag(m.body_inertia[b]) @ R.T)  # fmt: skip


class HeldLimit:
    """The held-object load of a plan's phases, and the slow-down that keeps it within
    `use_max`. seg: the Segments planner (its scene, checker and forward kinematics)."""

    def __init__(self, seg, use_max: float, grip: GripModel | None = None):
        self.seg, self.use_max = seg, float(use_max)
        self.grip = grip or GripModel.from_gripper()
        self.mass, self.com, self.inertia = object_inertia(seg.scene)
        self._labeler = None
        self._objects: dict = {}
        self.scaled: list[dict] = []  #: what was slowed: name, k, use before / after

    def _patch(self, T_grasp_object: np.ndarray) -> tuple[np.ndarray, float]:
        """Centre of the pads' contact patches (grasp frame) and their lever [m]."""
        if self._labeler is None:
            from planner.grasp.labels import GraspLabeler
            from planner.grasp.objects import from_trimesh_parts

            task = self.seg.scene.task
            self._labeler = GraspLabeler(
                from_trimesh_parts(task.name, task.object_parts(), task.object_mass)
            )
        G = np.linalg.inv(T_grasp_object)[None]  # T_object_grasp
        r = self._labeler._lines(G)
        return np.asarray(r["patch_centre"][0], float), float(r["patch_lever"][0])

    def held_object(self, held: Held) -> HeldObject:
        key = np.asarray(held.T_grasp_object, float).tobytes()
        if key not in self._objects:
            c, lever = self._patch(held.T_grasp_object)
            self._objects[key] = HeldObject.of(self.mass, self.com, self.inertia,
                                               held.T_grasp_object, c, lever)  # fmt: skip
        return self._objects[key]

    def load(self, Q: np.ndarray, arm: str, held: Held) -> dict:
        """planner.grip.held_load of the object held by arm along its samples Q (T, 6)."""
        _, T = self.seg._tcp(arm, Q)
        return held_load(T, SAMPLE_DT, self.held_object(held), self.grip)

    def bound(self, ph: Phase, held: Held) -> float:
        """The use ph's samples must stay within: use_max, or a little above the object's
        use at rest along the phase where gravity alone is above it."""
        Q = ph.q[held.arm]
        rest = float(self.static_use(Q[:: max(1, len(Q) // 50)], held.arm, held).max())
        return max(self.use_max, 1.02 * rest)

    def peak(self, ph: Phase, held: Held) -> float:
        return float(self.load(ph.q[held.arm], held.arm, held)["use"].max())

    def limit(self, ph: Phase, held: Held, accept) -> Phase:
        """ph, or ph slowed down (`slowed`) by the smallest factor (to 1 %) at which every
        sample's use is within `bound` and `accept(phase)` (the caller's checks: collisions,
        joint limits) holds. Raises HeldLimitError when no slow-down up to K_MAX does."""
        bound = self.bound(ph, held)
        before = self.peak(ph, held)
        if before <= bound:
            return ph
        hi = 1.0
        while True:  # a factor that is enough
            hi *= 1.25
            if hi > K_MAX:
                raise HeldLimitError(f"'{ph.name}': the held object's use {before:.2f} stays "
                                     f"above {bound:.2f} when slowed by {K_MAX}")  # fmt: skip
            cand = slowed(ph, hi)
            if self.peak(cand, held) <= bound:
                break
        lo, best = hi / 1.25, cand
        while hi / lo > 1.01:  # the smallest within 1 %
            mid = (lo * hi) ** 0.5
            cand = slowed(ph, mid)
            if self.peak(cand, held) <= bound:
                hi, best = mid, cand
            else:
                lo = mid
        for _ in range(20):  # the checks on the resampled phase; slower where they fail
            if accept(best) and self.peak(best, held) <= bound:
                break
            hi *= 1.05
            best = slowed(ph, hi)
        else:
            raise HeldLimitError(f"'{ph.name}': no slowed phase passes its checks")
        self.scaled.append({"name": ph.name, "k": best.duration / max(ph.duration, 1e-9),
                            "before": before, "after": self.peak(best, held), "bound": bound,
                            "before_s": ph.duration, "after_s": best.duration})  # fmt: skip
        return best

    def static_use(self, Q: np.ndarray, arm: str, held: Held) -> np.ndarray:
        """The use of the object held at rest at each of the samples Q (gravity only)."""
        _, T = self.seg._tcp(arm, Q)
        obj, out = self.held_object(held), np.empty(len(Q))
        for i, Ti in enumerate(T):
            out[i] = held_load(Ti[None], SAMPLE_DT, obj, self.grip)["use"][0]
        return out


def held_phases(phases: list[Phase], grips: dict) -> list[tuple[int, Held]]:
    """(index, Held) of each motion phase during which an arm holds the object. grips:
    id(grip phase) -> the Held it starts; a release of the holding arm ends it."""
    out, held = [], None
    for i, ph in enumerate(phases):
        if ph.kind == "grip" and id(ph) in grips:
            held = grips[id(ph)]
        elif ph.kind == "release" and held is not None and held.arm in ph.arms:
            held = None
        elif ph.is_motion and held is not None and held.arm in ph.arms:
            out.append((i, held))
    return out


def slowed(ph: Phase, k: float) -> Phase:
    """ph slowed down uniformly in time by about k (>= 1; the duration rounded up to whole
    2 ms periods): the same joint paths, both arms together, resampled every 2 ms from a C2
    cubic spline through its samples (its end velocities kept)."""
    from scipy.interpolate import CubicSpline

    n0 = len(ph.t)
    T0 = (n0 - 1) * SAMPLE_DT
    n = int(np.ceil(T0 * k / SAMPLE_DT - 1e-9)) + 1
    k = (n - 1) * SAMPLE_DT / T0
    t0 = np.arange(n0) * SAMPLE_DT
    tau = np.minimum(np.arange(n) * SAMPLE_DT / k, t0[-1])
    out = Phase(name=ph.name, kind=ph.kind, arms=ph.arms, t=np.arange(n) * SAMPLE_DT)
    for a in ph.arms:
        Q, V = ph.q[a], ph.qd[a]
        sp = CubicSpline(t0, Q, bc_type=((1, V[0]), (1, V[-1])))
        out.q[a] = sp(tau)
        out.qd[a] = sp(tau, 1) / k
        out.q[a][0], out.q[a][-1] = Q[0], Q[-1]
        out.qd[a][0], out.qd[a][-1] = V[0] / k, V[-1] / k
    return out
