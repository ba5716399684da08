"""Rerun logging of the planner (the one place it calls Rerun): the guided sampler's
candidates per diffusion step, the energy terms, and the chosen tuple with its grippers.

Entity paths: planner/candidates/{pk,pl,ho}, planner/energies/<term>, planner/chosen/<key>;
timeline `diffusion_step`. Rerun wants quaternions xyzw (converted here only).
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from twin.gripper import gripper_geometry
from twin.poses import mat_to_quat, xyzw

COLORS = {"pk": (230, 90, 60), "ho": (240, 200, 60), "rg": (80, 200, 120), "pl": (70, 130, 230)}


class SelectionTrace:
    """Collects the sampler's candidates (TCP positions) and mean energies per step."""

    def __init__(self):
        self.steps: list[dict] = []

    def __call__(self, step, t, m, batch, terms):
        tcp_z = gripper_geometry().tcp_z
        entry = {"step": step, "t": t, "m": m}
        for k in ("pk", "ho", "pl"):
            T = getattr(batch, k).detach().numpy()
            entry[k] = T[:, :3, 3] + tcp_z * T[:, :3, 2]
        entry["energies"] = {k: float(v.mean()) for k, v in (terms or {}).items()}
        self.steps.append(entry)

    def arrays(self) -> dict[str, np.ndarray]:
        """Flat arrays for an .npz: trace_<key> (S, N, 3), trace_step (S,), energies."""
        out = {"trace_step": np.array([s["step"] for s in self.steps])}
        for k in ("pk", "ho", "pl"):
            out[f"trace_{k}"] = np.stack([s[k] for s in self.steps]).astype(np.float32)
        names = sorted({n for s in self.steps for n in s["energies"]})
        for n in names:
            out[f"trace_energy_{n}"] = np.array([s["energies"].get(n, np.nan) for s in self.steps])
        return out


def log_trace(rec: rr.RecordingStream, arrays: dict) -> None:
    """Candidates at every diffusion step on the `diffusion_step` timeline."""
    for i, step in enumerate(arrays["trace_step"]):
        rec.set_time("diffusion_step", sequence=int(step))
        for k in ("pk", "ho", "pl"):
            rec.log(
                f"planner/candidates/{k}",
                rr.Points3D(arrays[f"trace_{k}"][i], radii=0.004, colors=COLORS[k]),
            )
        for key, v in arrays.items():
            if key.startswith("trace_energy_") and np.isfinite(v[i]):
                rec.log(f"planner/energies/{key[13:]}", rr.Scalars(float(v[i])))
    rec.reset_time()


def log_chosen(rec: rr.RecordingStream, key_poses: dict, width: float = 0.08) -> None:
    """The chosen tuple, each pose with the gripper's collision boxes (static)."""
    g = gripper_geometry()
    for k, T in key_poses.items():
        T = np.asarray(T)
        rec.log(
            f"planner/chosen/{k}",
            rr.Transform3D(
                translation=T[:3, 3], quaternion=rr.Quaternion(xyzw=xyzw(mat_to_quat(T[:3, :3])))
            ),
            static=True,
        )
        centers, halves = [], []
        for _name, c, h, side in g.boxes:
            c = np.array(c)
            c[0] += side * width / 2
            centers.append(c)
            halves.append(h)
        rec.log(
            f"planner/chosen/{k}/gripper",
            rr.Boxes3D(centers=centers, half_sizes=halves, colors=COLORS[k]),
            static=True,
        )


def write_selection_rrd(path, trace: dict | None, sel) -> None:
    """A Rerun file of a selection (`python -m planner select/plan --rrd`): the sampler's
    candidates per step (trace) and the chosen tuple's poses."""
    rec = rr.RecordingStream("bicompodiff-planner")
    rec.save(path)
    if trace:
        log_trace(rec, trace)
    if sel is not None and sel.best is not None:
        log_chosen(rec, sel.best.key_poses.as_dict())
    rec.flush()
    rec.disconnect()
