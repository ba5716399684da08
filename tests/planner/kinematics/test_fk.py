"""FK: numpy vs the MJCF flange site, torch vs numpy, mounting, gradients, bad input."""

import mujoco
import numpy as np
import pytest
import torch

from link.resources import MJCF_DIR
from planner.kinematics import fk_dh_np, fk_dh_torch, fk_np, fk_torch
from planner.kinematics.data import random_joints
from twin.cell import load_cell


def test_numpy_fk_matches_mjcf_flange_site():
    model = mujoco.MjModel.from_xml_path(str(MJCF_DIR / "ur12e" / "ur12e.xml"))
    mdata = mujoco.MjData(model)
    site = model.site("flange").id
    q = random_joints(np.random.default_rng(1), 300)
    T = fk_dh_np(q)
    for k in range(len(q)):
        mdata.qpos[:] = q[k]
        mujoco.mj_kinematics(model, mdata)
        np.testing.assert_allclose(T[k, :3, 3], mdata.site_xpos[site], atol=1e-6)
        np.testing.assert_allclose(T[k, :3, :3], mdata.site_xmat[site].reshape(3, 3), atol=1e-6)


def test_torch_fk_matches_numpy_and_mounting():
    cell = load_cell()
    q = random_joints(np.random.default_rng(2), 100)
    Twb = cell.T_world_base("left")
    Tfg = np.eye(4)
    Tfg[:3, 3] = [0.01, -0.02, 0.15]  # a non-trivial grasp offset
    ref = Twb @ fk_dh_np(q) @ Tfg
    np.testing.assert_allclose(fk_np(q, Twb, Tfg), ref, atol=1e-12)
    np.testing.assert_allclose(fk_torch(torch.as_tensor(q), Twb, Tfg).numpy(), ref, atol=1e-12)
    np.testing.assert_allclose(fk_dh_torch(torch.as_tensor(q)).numpy(), fk_dh_np(q), atol=1e-12)
    # batched over extra leading dims
    assert fk_dh_torch(torch.zeros(3, 8, 6)).shape == (3, 8, 4, 4)


def test_torch_fk_gradient_matches_finite_differences():
    q = torch.as_tensor(random_joints(np.random.default_rng(3), 4), dtype=torch.float64)
    q.requires_grad_(True)
    Tfg = torch.eye(4, dtype=torch.float64)
    Tfg[2, 3] = 0.2
    assert torch.autograd.gradcheck(lambda x: fk_torch(x, None, Tfg), (q,), eps=1e-6, atol=1e-7)


@pytest.mark.parametrize(
    "q, match",
    [
        (np.zeros((3, 5)), "shape"),
        (np.full((2, 6), np.nan), "NaN"),
    ],
)
def test_fk_bad_input_raises(q, match):
    with pytest.raises(ValueError, match=match):
        fk_dh_np(q)
    with pytest.raises(ValueError, match=match):
        fk_dh_torch(torch.as_tensor(q))
