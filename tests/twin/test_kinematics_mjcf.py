"""The MJCF flange equals an independent DH forward kinematics, for both mounted arms."""

import mujoco
import numpy as np
import pytest

from twin.cell import UR12E_DH_A, UR12E_DH_ALPHA, UR12E_DH_D, UR12E_Q_MAX, UR12E_Q_MIN
from twin.scene import build_scene


def dh_fk(q: np.ndarray) -> np.ndarray:
    """Standard DH: T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i), written independently."""
    T = np.eye(4)
    for qi, d, a, al in zip(q, UR12E_DH_D, UR12E_DH_A, UR12E_DH_ALPHA, strict=True):
        c, s, ca, sa = np.cos(qi), np.sin(qi), np.cos(al), np.sin(al)
        T = T @ np.array(
            [[c, -s * ca, s * sa, a * c], [s, c * ca, -c * sa, a * s], [0, sa, ca, d], [0, 0, 0, 1]]
        )
    return T


@pytest.mark.parametrize("arm", ["left", "right"])
def test_flange_matches_dh(arm):
    scene = build_scene("cup")
    m, ix = scene.model, scene.arms[arm]
    d = mujoco.MjData(m)
    T_wb = scene.cell.T_world_base(arm)
    rng = np.random.default_rng(1)
    worst_p, worst_r = 0.0, 0.0
    for _ in range(1000):
        q = rng.uniform(UR12E_Q_MIN, UR12E_Q_MAX)
        d.qpos[ix.qpos] = q
        mujoco.mj_kinematics(m, d)
        T = T_wb @ dh_fk(q)
        worst_p = max(worst_p, np.abs(d.site_xpos[ix.flange_site] - T[:3, 3]).max())
        dR = d.site_xmat[ix.flange_site].reshape(3, 3).T @ T[:3, :3]
        worst_r = max(worst_r, np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    assert worst_p < 1e-6, f"position error {worst_p:.2e} m"
    assert worst_r < 1e-6, f"rotation error {worst_r:.2e} rad"


def test_grasp_site_is_flange_times_mount():
    scene = build_scene("cup")
    m, ix = scene.model, scene.arms["left"]
    d = mujoco.MjData(m)
    d.qpos[ix.qpos] = [0.3, -1.2, 1.4, -0.9, -1.5, 0.7]
    mujoco.mj_kinematics(m, d)

    def T_site(s):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = d.site_xmat[s].reshape(3, 3), d.site_xpos[s]
        return T

    expected = T_site(ix.flange_site) @ scene.cell.T_flange_grasp
    np.testing.assert_allclose(T_site(ix.grasp_site), expected, atol=1e-9)
    tcp = T_site(ix.tcp_site)
    np.testing.assert_allclose(tcp[:3, 3], expected[:3, 3] + 0.19 * expected[:3, 2], atol=1e-9)
