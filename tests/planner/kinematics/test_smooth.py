"""Wrapped-L1 smoothness cost over branch hypotheses."""

import numpy as np
import torch

from planner.kinematics import pair_cost, smooth_cost


def test_pair_cost_is_wrapped_l1_minimised_over_allowed_pairs():
    a = torch.zeros(1, 2, 6, dtype=torch.float64)
    b = torch.zeros(1, 2, 6, dtype=torch.float64)
    a[0, 0, 0] = np.pi - 0.1  # wraps: distance 0.2 to -pi + 0.1
    b[0, 0, 0] = -np.pi + 0.1
    a[0, 1, :] = 1.0
    b[0, 1, :] = 1.5
    assert torch.isclose(pair_cost(a, b), torch.tensor(0.2, dtype=torch.float64))
    mask_a = torch.tensor([[False, True]])
    assert torch.isclose(pair_cost(a, b, mask_a=mask_a), torch.tensor(3.0, dtype=torch.float64))
    none = torch.tensor([[False, False]])
    assert torch.isinf(pair_cost(a, b, mask_a=none)).all()
    q = torch.zeros(1, 2, 6, dtype=torch.float64)
    assert torch.isclose(smooth_cost(a, b, q, q + 0.1), torch.tensor(0.8, dtype=torch.float64))
