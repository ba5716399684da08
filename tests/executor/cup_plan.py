"""A scripted plan for the `cup` task, built from the twin (the real planner is not ready).

The left arm picks the cup with the known good top-down grasp (tests/twin/grasp_scripts),
lifts it, carries it `shift` along +x, puts it down, releases and goes home; the right arm
makes a small pan move meanwhile so that both arms stream. The expected final object pose
goes into `settings["object_goal"]` (4x4), which the executor's metrics use instead of the
task target when present.
"""

from __future__ import annotations

import numpy as np
from grasp_scripts import arm_ik, grasp_cup
from scipy.interpolate import CubicSpline

from planner.plan import SAMPLE_DT, Phase, Plan, task_hash, write_plan
from twin.cell import UR12E_VMAX
from twin.sim import Twin

DT = SAMPLE_DT


def _quintic(n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _samples(duration: float) -> tuple[np.ndarray, int]:
    n = int(round(duration / DT)) + 1
    return np.arange(n) * DT, n


def joint_phase(name, kind, moves: dict, speed: float = 0.4, t_min: float = 1.0) -> Phase:
    """Joint-space moves q0 -> q1 per arm (same duration), quintic timing."""
    dist = max(float(np.max(np.abs(q1 - q0) / (speed * UR12E_VMAX))) for q0, q1 in moves.values())
    t, n = _samples(max(t_min, 1.875 * dist))  # quintic peak speed is 1.875x the mean
    s = _quintic(n)[:, None]
    ph = Phase(name=name, kind=kind, arms=tuple(moves), t=t)
    for a, (q0, q1) in moves.items():
        ph.q[a] = q0 + s * (q1 - q0)
        ph.qd[a] = np.gradient(ph.q[a], DT, axis=0)
    return ph


def cartesian_phase(tw, name, kind, arm, q0, T0, T1, duration) -> Phase:
    """Straight TCP line T0 -> T1 (orientation of T0), quintic timing; IK at 100 Hz nodes,
    cubic-spline interpolated to 500 Hz."""
    t, n = _samples(duration)
    nodes = np.arange(0, n, 5)
    if nodes[-1] != n - 1:
        nodes = np.append(nodes, n - 1)
    s = _quintic(n)
    qs, q = [], q0
    for i in nodes:
        T = T0.copy()
        T[:3, 3] = T0[:3, 3] + s[i] * (T1[:3, 3] - T0[:3, 3])
        q = arm_ik(tw, arm, T, q)
        qs.append(q)
    qs = np.array(qs)
    qs[0] = q0
    spl = CubicSpline(t[nodes], qs, axis=0, bc_type="clamped")
    ph = Phase(name=name, kind=kind, arms=(arm,), t=t)
    ph.q[arm] = spl(t)
    ph.qd[arm] = spl(t, 1)
    return ph


def build_cup_plan(path, shift=(0.12, 0.0, 0.0), speed: float = 0.4) -> Plan:
    tw = Twin("cup")
    cell = tw.scene.cell
    home = {a: cell.home(a) for a in ("left", "right")}
    G = grasp_cup(tw)
    G_flip = G.copy()
    G_flip[:3, :2] *= -1  # the same grasp turned 180 deg about the approach axis
    G = min(
        (G, G_flip),
        key=lambda g: np.max(np.abs(arm_ik(tw, "left", g, home["left"]) - home["left"])),
    )
    shift = np.asarray(shift, float)
    up = np.array([0.0, 0.0, 1.0])

    def at(T, dp):
        T = T.copy()
        T[:3, 3] += dp
        return T

    pre, lift = at(G, 0.10 * up), at(G, 0.15 * up)
    place_hi, place = at(G, shift + 0.15 * up), at(G, shift + 0.003 * up)
    away = at(G, shift + 0.10 * up)
    q_pre = arm_ik(tw, "left", pre, home["left"])
    q_wave = home["right"] + np.array([0.15, 0.05, 0, 0, 0, 0])
    phases = [
        joint_phase(
            "left home -> pre-pick, right wave",
            "move",
            {"left": (home["left"], q_pre), "right": (home["right"], q_wave)},
            speed,
        )
    ]
    phases.append(cartesian_phase(tw, "approach cup", "approach", "left", q_pre, pre, G, 1.0))
    q = phases[-1].q["left"][-1]
    phases.append(Phase(name="grip cup", kind="grip", arms=("left",)))
    phases.append(cartesian_phase(tw, "lift cup", "lift", "left", q, G, lift, 1.2))
    q = phases[-1].q["left"][-1]
    phases.append(cartesian_phase(tw, "carry cup", "move", "left", q, lift, place_hi, 1.5))
    q = phases[-1].q["left"][-1]
    phases.append(cartesian_phase(tw, "put cup down", "approach", "left", q, place_hi, place, 1.2))
    q = phases[-1].q["left"][-1]
    phases.append(Phase(name="release cup", kind="release", arms=("left",), width=0.12))
    phases.append(cartesian_phase(tw, "retreat", "retreat", "left", q, place, away, 0.8))
    q = phases[-1].q["left"][-1]
    phases.append(
        joint_phase(
            "both home",
            "move",
            {"left": (q, home["left"]), "right": (q_wave, home["right"])},
            speed,
        )
    )
    T_goal = tw.object_pose()
    T_goal[:3, 3] += shift
    plan = Plan(
        task="cup",
        task_hash=task_hash(tw.scene.task.spec_xml),
        seed=0,
        settings={"planner": "scripted test plan", "object_goal": T_goal.tolist()},
        key_poses={"pk": G, "pl": place},
        key_configs={"pk": {"left": phases[1].q["left"][-1]}},
        # a stand-in for the planner's candidates, so the recording path is exercised
        scores={"candidates": [{"step": 0, "T_world_grasp": [G.tolist()], "energies": {"e": 1}}]},
        q_start=home,
        phases=phases,
    )
    write_plan(plan, path)
    return plan
