"""A tuple planned again where physics showed the grips leave the object (planner.settle):
the place (and a handover's regrasp) follow from the carried pose, motion carries the object
there, the plan records it for the verification, and Planner.run tries it after a failed
rehearsal before the next-ranked tuple."""

from dataclasses import dataclass, field

import numpy as np
import pytest

from executor.rehearse import Rehearser
from planner.api import PlanConfig, Planner
from planner.handoff import ChosenTuple
from planner.motion.verify import verify_plan
from planner.plan import read_plan, write_plan
from planner.settle import SETTLE_DEG, settled_tuple
from twin.poses import axis_angle_to_mat


def _turn(deg: float, axis=(1.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = axis_angle_to_mat(axis, np.radians(deg))
    return T


def _pose(x, y, z) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _holds(**carried) -> list[dict]:
    return [{"stage": st, "T_carried": T.tolist()} for st, T in carried.items()]


G_PK = _pose(0.0, 0.0, 0.12) @ _turn(180.0)
G_PL = _pose(0.0, 0.03, 0.0) @ _turn(90.0, (0, 1, 0))
TARGET = _pose(0.1, 0.6, 0.05) @ _turn(90.0, (0, 0, 1))


def _direct() -> ChosenTuple:
    pk, pl = _pose(0.3, 0.5, 0.1), TARGET @ G_PK
    q = {k: np.zeros(6) for k in ("prepick", "pk", "pl", "preplace", "place")}
    return ChosenTuple({"pk": pk, "pl": pl}, ("left", "left"), q, G_PK, G_PK,
                       strategy="direct")  # fmt: skip


def _handover() -> ChosenTuple:
    ho = _pose(0.0, 0.7, 0.4)
    kp = {"pk": _pose(0.3, 0.5, 0.1), "ho": ho, "rg": ho @ np.linalg.inv(G_PK) @ G_PL,
          "pl": TARGET @ G_PL}  # fmt: skip
    q = {k: np.zeros(6) for k in ("pk", "ho", "prerg", "rg", "pl")}
    return ChosenTuple(kp, ("left", "right"), q, G_PK, G_PL)


def test_a_one_arm_place_follows_the_pose_the_object_is_carried_at():
    t = _direct()
    assert settled_tuple(t, _holds(pick=np.linalg.inv(G_PK)), TARGET) is None  # as planned
    carried = np.linalg.inv(G_PK) @ _turn(7.5, (0, 1, 0))  # tilted in the hand as it closed
    s, moved = settled_tuple(t, _holds(pick=carried), TARGET)
    assert moved["pick"][1] == pytest.approx(7.5, abs=1e-6)
    np.testing.assert_allclose(s.key_poses.pl @ carried, TARGET, atol=1e-12)  # lands on it
    np.testing.assert_allclose(s.key_poses.pk, t.key_poses.pk)  # the pick is the same
    np.testing.assert_allclose(s.settled["pick"], carried)
    assert set(s.q) == {"prepick", "pk"}  # motion solves the changed poses
    assert s.signature() != t.signature()
    assert settled_tuple(ChosenTuple.from_dict(s.to_dict()), _holds(pick=carried), TARGET) is None


def test_a_handover_regrasps_the_object_where_it_is_carried():
    t = _handover()
    pick = np.linalg.inv(G_PK) @ _turn(10.0)
    regrasp = np.linalg.inv(G_PL) @ _turn(20.0, (0, 0, 1))
    s, moved = settled_tuple(t, _holds(pick=pick, regrasp=regrasp), TARGET)
    # the object at HO is where the holding hand carries it; RG is the planned grasp on it
    np.testing.assert_allclose(s.key_poses.rg, t.key_poses.ho @ pick @ G_PL, atol=1e-12)
    # the pick moved it, so the new RG closes elsewhere: its place stays the planned one
    np.testing.assert_allclose(s.key_poses.pl, t.key_poses.pl)
    assert set(s.settled) == {"pick"} and moved["pick"][1] > SETTLE_DEG
    # the next rehearsal: the pick as settled, the regrasp turning in the receiving hand
    s2, _ = settled_tuple(s, _holds(pick=pick, regrasp=regrasp), TARGET)
    np.testing.assert_allclose(s2.key_poses.pl @ regrasp, TARGET, atol=1e-12)
    assert set(s2.settled) == {"pick", "regrasp"}
    assert settled_tuple(replace_stages(t), _holds(pick=pick), TARGET) is None


def replace_stages(t: ChosenTuple) -> ChosenTuple:
    """A composite of two parts (placement tuples are not settled)."""
    from dataclasses import replace

    part = replace(t, strategy="direct", roles=("left", "left"))
    return replace(t, strategy="placement", stages=(part, part))


@dataclass
class _Seen:
    """A rehearsal's answer, as executor.rehearse.Rehearsal has it."""

    ok: bool
    reason: str = ""
    holds: tuple = ()
    slip: dict | None = None
    wall_s: float = 0.0
    calls: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"ok": self.ok, "reason": self.reason}


def test_after_a_failed_rehearsal_the_settled_tuple_is_planned_and_verified(tmp_path):
    """The first rehearsal reports the cup carried 4 deg off in the hand and fails; the
    planner plans the same tuple settled, which the twin's own rehearsal then executes; the
    plan carries the settled grip, verifies collision-free at every sample with it, and
    keeps it through its file."""
    planner = Planner("cup")
    seen = []

    def rehearse(plan):
        seen.append(plan)
        if len(seen) > 1:
            return Rehearser()(plan)
        grip = next(ph for ph in plan.phases if ph.kind == "grip")
        T_init = planner.scene.task.T_world_object_init
        carried = np.linalg.inv(plan.key_poses["pk"]) @ T_init @ _turn(4.0, (0, 0, 1))
        holds = ({"stage": grip.stage, "T_carried": carried.tolist(), "arm": grip.arms[0]},)
        return _Seen(False, "object 20 mm and 4 deg from its target", holds)

    res = planner.run(PlanConfig(seed=0, strategy="direct"), rehearse=rehearse)
    assert res.ok, res.reason
    assert len(seen) == 2 and res.plan is seen[1]
    assert res.plan.scores["settled"]["moved"]["pick"]["deg"] == pytest.approx(4.0, abs=0.01)
    grip = next(ph for ph in res.plan.phases if ph.kind == "grip")
    assert grip.T_grasp_object is not None
    assert verify_plan(res.plan, planner.scene).ok
    res.write(tmp_path / "plan.json")
    back = read_plan(tmp_path / "plan.json")
    g2 = next(ph for ph in back.phases if ph.kind == "grip")
    np.testing.assert_allclose(g2.T_grasp_object, grip.T_grasp_object)
    write_plan(back, tmp_path / "again.json")
    assert verify_plan(back, planner.scene).ok
