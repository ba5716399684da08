"""A scripted plan for the `cup` task, built from the twin (the real planner is not ready).

The left arm picks the cup with the known good top-down grasp (tests/twin/grasp_scripts),
lifts it, carries it `shift` along +x, puts it down, releases and goes home; the right arm
makes a small pan move meanwhile so that both arms stream. The object ends `shift` away
from where it started (not at the task's target). Beside each plan a small selection trace
(plan.trace.npz, the planner's format) so that the recording's candidate path is exercised.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from planner.plan import SAMPLE_DT, Phase, Plan, task_hash, write_plan
from tests.twin.grasp_scripts import arm_ik, grasp_cup
from twin.cell import UR12E_VMAX
from twin.sim import Twin


def write_trace(plan_path, G: np.ndarray) -> None:
    """plan.trace.npz in the planner's format (planner.recording.SelectionTrace.arrays):
    two diffusion steps with the grasp's TCP as every candidate and one energy `e`."""
    tcp = G[:3, 3][None, None].repeat(2, 0).astype(np.float32)  # (S=2, N=1, 3)
    arrays = {"trace_step": np.array([0, 1]), "trace_energy_e": np.array([1.0, 0.5])}
    arrays |= {f"trace_{k}": tcp for k in ("pk", "ho", "pl")}
    np.savez_compressed(plan_path.with_suffix(".trace.npz"), **arrays)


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
    phases.append(Phase(name="grip cup", kind="grip", arms=("left",), stage="pick"))
    phases.append(cartesian_phase(tw, "lift cup", "lift", "left", q, G, lift, 1.2))
    q = phases[-1].q["left"][-1]
    phases.append(cartesian_phase(tw, "carry cup", "move", "left", q, lift, place_hi, 1.5))
    q = phases[-1].q["left"][-1]
    phases.append(cartesian_phase(tw, "put cup down", "approach", "left", q, place_hi, place, 1.2))
    q = phases[-1].q["left"][-1]
    phases.append(
        Phase(name="release cup", kind="release", arms=("left",), width=0.12, stage="place")
    )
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
    plan = Plan(
        task="cup",
        task_hash=task_hash(tw.scene.task.spec_xml),
        seed=0,
        settings={"planner": "scripted test plan"},
        key_poses={"pk": G, "pl": place},
        key_configs={"pk": {"left": phases[1].q["left"][-1]}},
        q_start=home,
        phases=phases,
    )
    write_trace(write_plan(plan, path), G)
    return plan


def _rz(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _wrap_near(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Joints (except the elbow, range +-pi) shifted by 2 pi k to lie nearest to ref."""
    out = q.copy()
    for j in (0, 1, 3, 4, 5):
        out[j] = ref[j] + (q[j] - ref[j] + np.pi) % (2 * np.pi) - np.pi
    return out


def _ik_any(tw, arm, T, seeds, ref=None) -> np.ndarray:
    """IK from several seeds (plus a grid of wrist variants of the first); the solution
    closest (joints wrapped) to `ref` (default: the first seed)."""
    from tests.twin.numik import solve_site_ik

    ix = tw.scene.arms[arm]
    ref = seeds[0] if ref is None else ref
    grid = [
        seeds[0] + np.array([dp, 0, 0, w1, w2, 0])
        for dp in (0.0, 0.6, -0.6)
        for w1 in (0.0, -np.pi / 2, np.pi / 2)
        for w2 in (0.0, np.pi / 2, -np.pi / 2, np.pi)
    ]
    best = None
    for q0 in list(seeds) + grid:
        qpos = tw.data.qpos.copy()
        qpos[ix.qpos] = q0
        q, res = solve_site_ik(tw.model, ix.grasp_site, ix.qpos, ix.dof, T, qpos, iters=300)
        if res < 1e-6:
            q = _wrap_near(q, ref)
            d = float(np.sum(np.abs(q - ref) / UR12E_VMAX))
            if best is None or d < best[0]:
                best = (d, q)
    assert best is not None, f"no IK solution for {arm}"
    return best[1]


def build_cup_handover_plan(path, speed: float = 0.4) -> Plan:
    """The whole sequence on `cup`: the left arm picks the lying cup, presents it in the
    handover region (turned 180 deg about the vertical), the right arm regrasps it from the
    side at its mouth end, the left lets go, and the right stands it upright on the target.
    The goal is the task's own target (no object_goal override)."""
    tw = Twin("cup")
    cell = tw.scene.cell
    home = {a: cell.home(a) for a in ("left", "right")}
    T_init, T_target = tw.object_pose(), tw.scene.task.T_world_object_target.copy()
    G = grasp_cup(tw)
    G_flip = G.copy()
    G_flip[:3, :2] *= -1
    G = min(
        (G, G_flip),
        key=lambda g: np.max(np.abs(arm_ik(tw, "left", g, home["left"]) - home["left"])),
    )
    up = np.array([0.0, 0.0, 1.0])

    def at(T, dp):
        T = T.copy()
        T[:3, 3] += dp
        return T

    # object pose at the handover: cup axis centre at the region centre, turned 180 deg
    axis_c = np.array([-0.0042, 0.0, 0.0093])  # cup axis midpoint in the object frame
    T_ho = _rz(180.0) @ T_init
    T_ho[:3, 3] = cell.handover_center - T_ho[:3, :3] @ axis_c
    g_ho_left = T_ho @ np.linalg.inv(T_init) @ G
    # the right's grasp in the object frame: approach +x_obj (away from the handle), close
    # along y_obj, at the mouth end
    X = np.eye(4)
    X[:3, :3] = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0]])
    X[:3, 3] = np.array([-0.0042, 0.0, 0.0393]) - 0.19 * np.array([1.0, 0, 0])
    g_rg = T_ho @ X
    g_pl = at(T_target @ X, 0.003 * up)
    a_rg = g_rg[:3, 2]
    pre_rg = at(g_rg, -0.10 * a_rg)
    a_pl = g_pl[:3, 2]

    pre, lift = at(G, 0.10 * up), at(G, 0.15 * up)
    q_pre = arm_ik(tw, "left", pre, home["left"])
    phases = [joint_phase("left home -> pre-pick", "move", {"left": (home["left"], q_pre)}, speed)]
    phases.append(cartesian_phase(tw, "approach cup", "approach", "left", q_pre, pre, G, 1.0))
    q_pk = phases[-1].q["left"][-1]
    phases.append(Phase(name="pick", kind="grip", arms=("left",), stage="pick"))
    phases.append(cartesian_phase(tw, "lift cup", "lift", "left", q_pk, G, lift, 1.2))
    q = phases[-1].q["left"][-1]
    seeds = [q + np.array([0, 0, 0, 0, 0, s]) for s in (np.pi, -np.pi)] + [q]
    q_hoL = _ik_any(tw, "left", g_ho_left, seeds)
    q_pre_rg = _ik_any(tw, "right", pre_rg, [home["right"]])
    phases.append(
        joint_phase(
            "present cup / right to pre-regrasp",
            "move",
            {"left": (q, q_hoL), "right": (home["right"], q_pre_rg)},
            speed,
        )
    )
    phases.append(
        cartesian_phase(tw, "right approach", "approach", "right", q_pre_rg, pre_rg, g_rg, 1.0)
    )
    q_rg = phases[-1].q["right"][-1]
    phases.append(Phase(name="regrasp", kind="grip", arms=("right",), stage="regrasp"))
    phases.append(
        Phase(name="left lets go", kind="release", arms=("left",), width=0.12, stage="handover")
    )
    phases.append(
        cartesian_phase(
            tw, "left retreat", "retreat", "left", q_hoL, g_ho_left, at(g_ho_left, 0.1 * up), 0.8
        )
    )
    q = phases[-1].q["left"][-1]
    pl_hi = at(g_pl, 0.12 * up)
    q_plhi = _ik_any(tw, "right", pl_hi, [q_rg, home["right"]])
    phases.append(
        joint_phase(
            "left home / right carries to the target",
            "move",
            {"left": (q, home["left"]), "right": (q_rg, q_plhi)},
            speed,
        )
    )
    phases.append(
        cartesian_phase(tw, "put cup down", "approach", "right", q_plhi, pl_hi, g_pl, 1.2)
    )
    q_pl = phases[-1].q["right"][-1]
    phases.append(Phase(name="place", kind="release", arms=("right",), width=0.12, stage="place"))
    away = at(g_pl, -0.10 * a_pl)
    phases.append(cartesian_phase(tw, "right retreat", "retreat", "right", q_pl, g_pl, away, 0.8))
    q = phases[-1].q["right"][-1]
    clear = at(away, 0.2 * up)  # well above the cup before the wrist swings home
    phases.append(cartesian_phase(tw, "right clear", "retreat", "right", q, away, clear, 1.0))
    q = phases[-1].q["right"][-1]
    phases.append(joint_phase("right home", "move", {"right": (q, home["right"])}, speed))
    plan = Plan(
        task="cup",
        task_hash=task_hash(tw.scene.task.spec_xml),
        seed=0,
        settings={"planner": "scripted handover test plan"},
        key_poses={"pk": G, "ho": g_ho_left, "rg": g_rg, "pl": g_pl},
        key_configs={
            "pk": {"left": q_pk},
            "ho": {"left": q_hoL},
            "rg": {"right": q_rg},
            "pl": {"right": q_pl},
        },
        q_start=home,
        phases=phases,
    )
    write_trace(write_plan(plan, path), G)
    return plan
