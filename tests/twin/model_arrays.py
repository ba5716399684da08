"""Compare two compiled MuJoCo models array by array (the task files' equivalence tests)."""

import mujoco
import numpy as np

#: the asset file paths (where a mesh was read from), not the model
_SKIP = {"paths", "mesh_pathadr"}


def model_diffs(a: mujoco.MjModel, b: mujoco.MjModel, tol: float = 0.0) -> list[str]:
    """Names of the MjModel arrays (and options) that differ: exactly, or (floats) beyond a
    relative and absolute tolerance tol."""
    out = []
    for k in dir(a):
        if k.startswith("_") or k in _SKIP:
            continue
        x = getattr(a, k)
        if not isinstance(x, np.ndarray):
            continue
        y = getattr(b, k)
        if x.shape != y.shape:
            out.append(k)
        elif tol == 0.0 or x.dtype.kind not in "fc":
            if not np.array_equal(x, y):
                out.append(k)
        elif not np.allclose(x, y, rtol=tol, atol=tol):
            out.append(k)
    for k in ("timestep", "integrator", "cone", "impratio"):
        if getattr(a.opt, k) != getattr(b.opt, k):
            out.append(f"opt.{k}")
    return out
