"""Picture of sampled grasps on a task object: `python -m planner.grasp.render cup -o PNG`.

Offscreen MuJoCo rendering (MUJOCO_GL=egl): the object's convex parts plus one gripper copy
per grasp at its pose (fingers at the contact opening), the top grasps by confidence green,
the rest grey-blue, grippers translucent so the object shows through.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import mujoco
import numpy as np
import torch

from twin.gripper import GRIPPER_XML

from .labels import GraspLabeler
from .objects import GraspObject
from .prior import Discriminator, GraspPrior

PALETTE = (
    (0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
    (0.58, 0.4, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5),
    (0.74, 0.74, 0.13), (0.09, 0.75, 0.81), (0.2, 0.2, 0.6), (0.6, 0.2, 0.2),
)  # fmt: skip


def grasp_picture(
    obj: GraspObject, T: np.ndarray, widths: np.ndarray, good: np.ndarray, size=(720, 600)
) -> np.ndarray:
    """RGB image (H, 2 W, 3), two views of grasps T (G, 4, 4) on obj (object frame = world)."""
    s = mujoco.MjSpec()
    s.visual.global_.offwidth, s.visual.global_.offheight = size
    s.worldbody.add_light(pos=[0.3, -0.3, 0.8], dir=[-0.3, 0.3, -0.8], diffuse=[0.8] * 3)
    s.worldbody.add_light(pos=[-0.4, 0.4, 0.6], dir=[0.4, -0.4, -0.6], diffuse=[0.4] * 3)
    s.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[1.0, 1.0, 1.0],
        rgb2=[0.75, 0.8, 0.85],
        width=256,
        height=256,
    )
    s.visual.headlight.ambient = [0.35, 0.35, 0.35]
    for k, p in enumerate(obj.parts):
        s.add_mesh(name=f"part{k}", uservert=p.vertices.reshape(-1).tolist())
        s.worldbody.add_geom(
            type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"part{k}", rgba=[0.85, 0.55, 0.2, 1]
        )
    s.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    s.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    s.option.impratio = 100
    for i, Ti in enumerate(T):
        grip = mujoco.MjSpec.from_file(str(GRIPPER_XML))
        q = np.empty(4)
        mujoco.mju_mat2Quat(q, np.ascontiguousarray(Ti[:3, :3]).reshape(-1))
        body = s.worldbody.add_body(name=f"h{i}", pos=Ti[:3, 3].tolist(), quat=q.tolist())
        s.attach(grip, prefix=f"g{i}/", frame=body.add_frame())
    m = s.compile()
    d = mujoco.MjData(m)
    for i in range(len(T)):
        for side in ("left", "right"):
            d.qpos[m.joint(f"g{i}/finger_{side}_joint").qposadr[0]] = widths[i] / 2
        # one hue per grasp so each can be told apart; failing ones (labels) in grey
        hue = PALETTE[i % len(PALETTE)]
        rgba = [*hue, 0.45] if good[i] else [0.55, 0.55, 0.6, 0.25]
        for g in range(m.ngeom):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
            if m.geom_group[g] == 2 and m.geom_bodyid[g] and name == "":
                root = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g])
                if root.startswith(f"g{i}/"):
                    m.geom_rgba[g] = rgba
    mujoco.mj_forward(m, d)
    opt = mujoco.MjvOption()
    opt.geomgroup[:] = [1, 0, 1, 0, 0, 0]
    views = []
    with mujoco.Renderer(m, size[1], size[0]) as r:
        for az, el in ((135, -30), (45, 35)):
            cam = mujoco.MjvCamera()
            cam.lookat[:] = 0.4 * T[:, :3, 3].mean(0)
            cam.distance, cam.azimuth, cam.elevation = 0.7, az, el
            r.update_scene(d, cam, opt)
            views.append(r.render())
    return np.concatenate(views, axis=1)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("task", nargs="?", default="cup")
    ap.add_argument("-o", "--out", type=Path, default=Path("docs/grasp_samples.png"))
    ap.add_argument("--n", type=int, default=200, help="grasps sampled")
    ap.add_argument("--show", type=int, default=12, help="grasps drawn (top by confidence)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    from PIL import Image

    from .objects import task_objects

    [(name, obj, cloud)] = task_objects([args.task])
    T = GraspPrior.load().sample(cloud, args.n, args.seed)
    conf = Discriminator.load().score(cloud, T)
    order = np.argsort(-conf)[: args.show]
    L = GraspLabeler(obj).label(T[order])
    img = grasp_picture(obj, T[order], np.maximum(L.width_contact, 0.01), conf[order] >= 0.5)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(args.out)
    print(f"wrote {args.out}: top {args.show} of {args.n} grasps on {name}")


if __name__ == "__main__":
    main()
