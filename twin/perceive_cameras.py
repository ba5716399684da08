"""The object's pose from the depth cameras: segment, fuse, register (docs/perception.md §4).

    est = estimate_object_pose("cup", seed=0)     # a Scene, a Task, a built-in name or a path
    T_world_object, fitness, clouds = est         # or est.T_world_object, est.fitness, ...

For a state of the twin (default: the home keyframe, the object at its initial pose):

1. observe: each camera of the cell config renders its depth and the D435 noise model
   spoils it (twin.cameras, seeded);
2. expect: the cell without the object (table, fixtures, the arms at their state) is
   rendered exactly from the same cameras: the depth the camera would see were the object
   not there;
3. segment: a pixel is the object's where its measured depth lies in front of the expected
   one by more than SEG_SIGMAS axial standard deviations at that depth (or where nothing
   was expected); a 3 x 3 opening removes the mixed pixels along the edges of the
   fixtures and the arms, and the isolated noise pixels;
4. fuse: the views' pixels back-projected to the world, thinned to a VOXEL_M grid, the
   points without neighbours dropped, and the largest cluster kept (points closer than
   CLUSTER_M are connected);
5. register the object's mesh (known: the task file's collision geoms) to the cloud:
   a global step (GLOBAL_ROTATIONS rotations, each with the centroids aligned and a few
   point-to-plane ICP iterations on a subsample, ranked by a truncated distance), then
   point-to-plane ICP from the best REFINE candidates on the whole cloud, and the final
   choice by fitness less the free-space violations (the registered model in front of what a
   camera saw through).

MuJoCo's segmentation is never used here (the benchmark uses it to evaluate the mask).
fitness: the fraction of the cloud's points within INLIER_M of the registered model's
surface (Open3D's "fitness").
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
import trimesh
from scipy import ndimage
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from twin.cameras import CameraRig, backproject, rms_axial_error
from twin.scene import Scene, build_scene
from twin.task import Task

SEG_SIGMAS = 3.5  #: a pixel is the object's when nearer than expected by this many sigma ...
SEG_MIN_M = 0.004  #: ... and by at least this much [m]
SMOOTH_PX = 2  #: the object's depth is smoothed over (2 SMOOTH_PX + 1)² pixels (smooth_depth)
VOXEL_M = 0.002  #: [m] the fused cloud's grid
CLUSTER_M = 0.012  #: [m] points closer than this are one cluster
MODEL_POINTS = 3000  #: points on the object's surface (its exposed faces)
GLOBAL_ROTATIONS = 576  #: rotations tried by the global step
GLOBAL_POINTS = 100  #: cloud points each is scored on
REFINE = 24  #: distinct candidates of the global step refined on MID_POINTS ...
MID_POINTS = 400
FINAL = 2  #: ... and the best of them on the whole cloud, from 10 starts each
FSV_POINTS = 300  #: model points the ranking checks for free-space violations
FSV_WEIGHT = 3.0  #: a violation fraction counts this many times against the fitness
ICP_ITERS = 15
SHIFT_M = 0.006  #: [m] the final starts' shifts
INLIER_M = 0.005  #: [m] fitness: points within this distance of the registered surface
MAX_CLOUD = 1500  #: cloud points used by the refinement at most
#: an estimate sunk into what the object stands on by up to this is lifted out of it [m]
REST_MAX_M = 0.005
REST_CLEAR_M = 0.0002  #: ... and left this far above it [m]


@dataclass
class PoseEstimate:
    """What estimate_object_pose returns; unpacks as (T_world_object, fitness, clouds)."""

    T_world_object: np.ndarray  #: (4, 4)
    fitness: float  #: fraction of the cloud within INLIER_M of the registered surface
    #: 'object': (N, 3) the fused world cloud registered against; '<camera>': (M, 3) that
    #: view's segmented points before fusion
    clouds: dict
    rmse_m: float = float("nan")  #: RMS distance of the inliers
    free_space_violation: float = float("nan")  #: fraction of model points seen through
    lift_m: float = 0.0  #: how far the registered pose was lifted onto its support (rest_on)
    masks: dict = field(default_factory=dict, repr=False)  #: camera -> (H, W) bool
    depths: dict = field(default_factory=dict, repr=False)  #: camera -> noisy depth
    timings_s: dict = field(default_factory=dict)  #: render, segment, register, total

    def __iter__(self):
        return iter((self.T_world_object, self.fitness, self.clouds))


# --- the object's model --------------------------------------------------------------------


def _hull_planes(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    hull = mesh.convex_hull
    n = hull.face_normals
    return n, np.einsum("ij,ij->i", n, hull.vertices[hull.faces[:, 0]])


def model_points(task: Task, n: int = MODEL_POINTS, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) points and normals on the object's exposed surface in its body frame: sampled
    on its convex parts, less the points inside another part (faces where parts overlap)."""
    parts = task.object_parts()
    mesh = trimesh.util.concatenate(parts)
    P, fid = trimesh.sample.sample_surface(mesh, 3 * n, seed=seed)
    N = mesh.face_normals[fid]
    owner = np.repeat(np.arange(len(parts)), [len(p.faces) for p in parts])[fid]
    keep = np.ones(len(P), bool)
    for k, part in enumerate(parts):
        nrm, off = _hull_planes(part)
        inside = np.all(P @ nrm.T - off < -1e-4, axis=1)
        keep &= ~(inside & (owner != k))
    P, N = P[keep][:n], N[keep][:n]
    return np.asarray(P, float), np.asarray(N, float)


# --- segmentation and fusion ---------------------------------------------------------------


def segment(depth: np.ndarray, expected: np.ndarray, cam) -> np.ndarray:
    """(H, W) bool: pixels nearer than the expected depth (module doc, step 3)."""
    valid = depth > 0
    sigma = np.where(valid, rms_axial_error(1.0, cam) * depth.astype(float) ** 2, 0.0)
    tau = np.maximum(SEG_SIGMAS * sigma, SEG_MIN_M)
    nearer = valid & ((expected <= 0) | (depth < expected - tau))
    return ndimage.binary_opening(nearer, structure=np.ones((3, 3), bool))


def smooth_depth(depth: np.ndarray, mask: np.ndarray, cam, radius: int = SMOOTH_PX):
    """The depth of the mask's pixels averaged (in disparity) over the mask's valid pixels in
    a (2 radius + 1)² window whose depth lies within 3 axial sigma of the centre's: an
    edge-preserving spatial filter like the RealSense SDK's, which cuts the per-pixel axial
    noise by up to the window's side."""
    z = np.where(mask, depth.astype(float), 0.0)
    inv = np.divide(1.0, z, out=np.zeros_like(z), where=z > 0)
    tol = SEG_SIGMAS * rms_axial_error(1.0, cam) * z**2
    acc = np.zeros_like(z)
    cnt = np.zeros_like(z)
    H, W = z.shape
    zp = np.pad(z, radius)
    ip = np.pad(inv, radius)
    for dv in range(-radius, radius + 1):
        for du in range(-radius, radius + 1):
            zn = zp[radius + dv : radius + dv + H, radius + du : radius + du + W]
            ok = (zn > 0) & (np.abs(zn - z) <= tol)
            acc += np.where(ok, ip[radius + dv : radius + dv + H, radius + du : radius + du + W], 0)
            cnt += ok
    out = np.divide(cnt, acc, out=np.zeros_like(z), where=(acc > 0) & mask)
    return out


def voxel_down(P: np.ndarray, voxel: float = VOXEL_M) -> np.ndarray:
    """One point (the mean) per occupied voxel."""
    if len(P) == 0:
        return P
    keys = np.floor(P / voxel).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    out = np.zeros((len(counts), 3))
    np.add.at(out, inv, P)
    return out / counts[:, None]


def largest_cluster(P: np.ndarray, radius: float = CLUSTER_M, min_neighbours: int = 3):
    """The points of the largest cluster (points closer than radius connected), after
    dropping points with fewer than min_neighbours within radius."""
    if len(P) < 4:
        return P
    tree = cKDTree(P)
    nb = tree.query_ball_point(P, radius, return_length=True)
    P = P[nb > min_neighbours]
    if len(P) < 4:
        return P
    pairs = cKDTree(P).query_pairs(radius, output_type="ndarray")
    import scipy.sparse as sp

    g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(P),) * 2)
    _, labels = connected_components(g, directed=False)
    return P[labels == np.bincount(labels).argmax()]


# --- registration --------------------------------------------------------------------------


def _skew_exp(w: np.ndarray) -> np.ndarray:
    """(K, 3) rotation vectors -> (K, 3, 3) rotations."""
    return Rotation.from_rotvec(w).as_matrix().reshape(-1, 3, 3)


def icp_point_to_plane(
    S: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    tree: cKDTree,
    M: np.ndarray,
    Nm: np.ndarray,
    iters: int,
    max_dist,
    rays: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Batched point-to-plane ICP of the cloud S (N, 3) onto the model (M, normals Nm, its
    KD-tree), from K starts R (K, 3, 3), t (K, 3) (the transform from the cloud's frame to
    the model's). max_dist: the correspondence cut-off [m], a number or a per-iteration
    callable. rays: (N, 3) the unit direction from the camera that saw each point to it (in
    the cloud's frame: the world's axes); where given, a point is matched only to a model
    point whose normal faces that camera (a camera sees no face turned away from it).
    Returns the refined R, t."""
    R, t = R.copy(), t.copy()
    K, N = len(R), len(S)
    for it in range(iters):
        cut = max_dist(it) if callable(max_dist) else max_dist
        P = np.einsum("kij,nj->kni", R, S) + t[:, None, :]  # (K, N, 3): R_k s + t_k
        d, idx = tree.query(P.reshape(-1, 3), distance_upper_bound=cut)
        ok = np.isfinite(d)
        idx = np.where(ok, idx, 0)
        m, n = M[idx].reshape(K, N, 3), Nm[idx].reshape(K, N, 3)
        ok = ok.reshape(K, N)
        if rays is not None:  # the model's normal, in the object frame, against R_k ray
            ok &= np.sum(n * np.einsum("kij,nj->kni", R, rays), axis=-1) < 0
        w = ok[..., None].astype(float)
        r = np.sum((P - m) * n, axis=-1, keepdims=True)  # (K, N, 1)
        J = np.concatenate([np.cross(P, n), n], axis=-1)  # (K, N, 6)
        Jw = J * w
        H = Jw.transpose(0, 2, 1) @ J + 1e-6 * np.eye(6)
        g = (Jw.transpose(0, 2, 1) @ r)[..., 0]
        x = -np.linalg.solve(H, g[..., None])[..., 0]
        dR = _skew_exp(x[:, :3])
        R = dR @ R
        t = np.einsum("kij,kj->ki", dR, t) + x[:, 3:]
    return R, t


def _rotations(n: int) -> np.ndarray:
    """n rotations spread over SO(3) (deterministic): the 24 of the cube's group times
    n/24 random ones (seeded)."""
    group = Rotation.create_group("O").as_matrix()
    extra = Rotation.random(max(1, n // 24), random_state=12345).as_matrix()
    return np.einsum("aij,bjk->abik", extra, group).reshape(-1, 3, 3)[:n]


def free_space_violation(
    T_world_object: np.ndarray, M: np.ndarray, cams, depths, margin: float = 0.01
) -> float:
    """The fraction of model points that a camera saw through: projected into its image,
    nearer than the measured depth there by more than margin."""
    Pw = M @ T_world_object[:3, :3].T + T_world_object[:3, 3]
    bad = tot = 0
    for cam, z in zip(cams, depths, strict=True):
        T = np.linalg.inv(cam.T_world_cam)
        Pc = Pw @ T[:3, :3].T + T[:3, 3]
        front = Pc[:, 2] > 1e-3
        u = np.floor(cam.fx * Pc[:, 0] / np.maximum(Pc[:, 2], 1e-3) + cam.cx).astype(int)
        v = np.floor(cam.fy * Pc[:, 1] / np.maximum(Pc[:, 2], 1e-3) + cam.cy).astype(int)
        inside = front & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        zm = np.zeros(len(Pc))
        zm[inside] = z[v[inside], u[inside]]
        seen = inside & (zm > 0)
        bad += int(np.sum(seen & (Pc[:, 2] < zm - margin)))
        tot += int(np.sum(seen))
    return bad / tot if tot else 0.0


def view_rays(cloud: np.ndarray, cams, views) -> np.ndarray:
    """(N, 3) the unit direction to each point of the fused cloud from the camera that saw it:
    the camera whose own segmented points (views, one array per camera) come nearest it."""
    best = np.full(len(cloud), np.inf)
    rays = np.zeros_like(cloud, dtype=float)
    for cam, P in zip(cams, views, strict=True):
        if len(P) == 0:
            continue
        d, _ = cKDTree(P).query(cloud)
        r = cloud - cam.T_world_cam[:3, 3]
        r /= np.linalg.norm(r, axis=1, keepdims=True)
        nearer = d < best
        best[nearer] = d[nearer]
        rays[nearer] = r[nearer]
    return rays


def _pose_T(R: np.ndarray, t: np.ndarray, c: np.ndarray) -> np.ndarray:
    """T_world_object of the cloud-to-model transform x_obj = R (x_world - c) + t."""
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = c - R.T @ t
    return T


def _distinct(order, R, t, n: int) -> list[int]:
    """The first n of order that lie 10 deg or 5 mm from every one before them."""
    picked: list[int] = []
    for k in order:
        if len(picked) == n:
            break
        if all(
            np.linalg.norm(t[k] - t[j]) > 0.005
            or np.arccos(np.clip((np.trace(R[k].T @ R[j]) - 1) / 2, -1, 1)) > np.radians(10)
            for j in picked
        ):
            picked.append(int(k))
    return picked


def static_hulls(scene: Scene, data: mujoco.MjData | None = None) -> list:
    """(normals (F, 3), offsets (F,)) of each static collision geom's convex hull in the world
    (table, fixtures: the known cell; MuJoCo collides them as convex shapes)."""
    from twin.pointcloud import geom_mesh_world

    m = scene.model
    d = _home_data(scene) if data is None else data
    out = []
    for g in scene.scene_geoms:
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            n = d.geom_xmat[g].reshape(3, 3)[:, 2]
            out.append((n[None], np.array([n @ d.geom_xpos[g]])))
            continue
        out.append(_hull_planes(geom_mesh_world(m, d, g)))
    return out


def penetration(T_world_object: np.ndarray, M: np.ndarray, hulls, depth: float = 0.003):
    """The fraction of model points deeper than `depth` inside a static geom at this pose."""
    if not hulls:
        return 0.0
    Pw = M @ T_world_object[:3, :3].T + T_world_object[:3, 3]
    inside = np.zeros(len(Pw), bool)
    for n, h in hulls:
        inside |= (Pw @ n.T - h).max(axis=1) < -depth
    return float(inside.mean())


def rest_on(T_world_object: np.ndarray, M: np.ndarray, hulls, max_lift: float = REST_MAX_M):
    """(T, lift [m]): the pose lifted straight up, by the least amount that takes every model
    point out of the static geoms (plus REST_CLEAR_M), where that is at most `max_lift`;
    else the pose unchanged and lift 0. A view from above misses the face the object stands
    on, so its registration may sink a millimetre into the table or a stand; the object rests
    on it, and a planner given a pose inside a fixture finds every grasp's lift colliding."""
    Pw = M @ T_world_object[:3, :3].T + T_world_object[:3, 3]
    need = 0.0
    for n, h in hulls:
        g = Pw @ n.T - h  # (N, F) signed distances to the hull's face planes; inside: all < 0
        inside = g.max(axis=1) < 0
        up = n[:, 2] > 1e-6
        if not inside.any() or not up.any():
            continue
        # per point inside, the least lift that takes it out through a face facing up
        need = max(need, float((-g[inside][:, up] / n[up, 2]).min(axis=1).max()))
    if need <= 0.0 or need > max_lift:
        return T_world_object, 0.0
    T = np.array(T_world_object, float)
    T[2, 3] += need + REST_CLEAR_M
    return T, need + REST_CLEAR_M


def register(
    cloud: np.ndarray,
    M: np.ndarray,
    Nm: np.ndarray,
    cams=(),
    depths=(),
    seed: int = 0,
    hulls=(),
    view_dir: np.ndarray | None = None,
    rays: np.ndarray | None = None,
) -> tuple[np.ndarray, float, float, float]:
    """T_world_object (4, 4), fitness, inlier RMSE [m] and free-space violation of the model
    (M, normals Nm, object frame) registered to the world cloud (module doc, step 5).
    view_dir: the mean direction from the cameras to the cloud (weighted by the points each
    view gave), along which the final starts are shifted. rays: (N, 3) each cloud point's
    viewing direction (view_rays); where given, ICP matches points only to model faces
    turned toward the camera that saw them."""
    rng = np.random.default_rng(seed)
    tree = cKDTree(M)
    size = float(np.linalg.norm(M.max(0) - M.min(0)))
    c = cloud.mean(0)
    S = cloud - c  # the cloud about its centroid
    D = None if rays is None else np.asarray(rays, float)
    if len(S) > MAX_CLOUD:
        keep = rng.choice(len(S), MAX_CLOUD, replace=False)
        S = S[keep]
        D = None if D is None else D[keep]
    i_sub = rng.choice(len(S), min(GLOBAL_POINTS, len(S)), replace=False)
    i_mid = rng.choice(len(S), min(MID_POINTS, len(S)), replace=False)
    sub, mid = S[i_sub], S[i_mid]
    D_sub, D_mid = (None, None) if D is None else (D[i_sub], D[i_mid])
    M_few = M[rng.choice(len(M), min(FSV_POINTS, len(M)), replace=False)]

    def fsv(R, t, Mx):
        """free-space violations + penetrations of the static scene, per candidate"""
        out = np.zeros(len(R))
        for k, (r, tt) in enumerate(zip(R, t, strict=True)):
            T = _pose_T(r, tt, c)
            if len(cams):
                out[k] += free_space_violation(T, Mx, cams, depths)
            out[k] += penetration(T, Mx, hulls)
        return out

    # global: every rotation, the centroid on the model's centroid, a few coarse iterations;
    # ranked by the truncated distance and the free-space violations
    R0 = _rotations(GLOBAL_ROTATIONS)
    t0 = np.broadcast_to(M.mean(0), (len(R0), 3)).copy()
    R1, t1 = icp_point_to_plane(sub, R0, t0, tree, M, Nm, 3, 0.5 * size, D_sub)
    d, _ = tree.query((np.einsum("kij,nj->kni", R1, sub) + t1[:, None, :]).reshape(-1, 3))
    score = np.minimum(d.reshape(len(R1), -1), 0.01).mean(1) / 0.01 + FSV_WEIGHT * fsv(
        R1, t1, M_few
    )
    k1 = _distinct(np.argsort(score), R1, t1, REFINE)
    # refine the best distinct ones on more points
    sched = lambda it: max(0.004, 0.03 * (1 - it / 8))  # noqa: E731
    R2, t2 = icp_point_to_plane(mid, R1[k1], t1[k1], tree, M, Nm, 10, sched, D_mid)
    d, _ = tree.query((np.einsum("kij,nj->kni", R2, mid) + t2[:, None, :]).reshape(-1, 3))
    key2 = (d.reshape(len(R2), -1) < INLIER_M).mean(1) - FSV_WEIGHT * fsv(R2, t2, M_few)
    k2 = np.argsort(-key2)[:FINAL]
    # the best few, each also from starts shifted in the world along the cameras' mean
    # viewing direction (a partial view's fit slides toward the cameras) and across it, on
    # the whole cloud
    v = np.array([0.0, 1.0, 0.0]) if view_dir is None else view_dir / np.linalg.norm(view_dir)
    a = np.cross(v, [0.0, 0.0, 1.0]) if abs(v[2]) < 0.9 else np.cross(v, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(v, a)
    down = np.array([0.0, 0.0, -1.0])  # and down: a view from above misses what it rests on
    shifts = SHIFT_M * np.array([[0, 0, 0], v, 2 * v, -v, a, -a, b, -b, down, 2 * down])
    R3 = np.repeat(R2[k2], len(shifts), axis=0)
    # a world shift d of the pose: x_obj = R (x - c) + t - R d
    t3 = (t2[k2][:, None, :] - np.einsum("kij,sj->ksi", R2[k2], shifts)).reshape(-1, 3)
    fine = lambda it: max(INLIER_M, 0.02 * (1 - it / 8))  # noqa: E731
    R3, t3 = icp_point_to_plane(S, R3, t3, tree, M, Nm, ICP_ITERS, fine, D)
    # the final choice: fitness less the free-space violations and penetrations
    cands = [_pose_T(R, t, c) for R, t in zip(R3, t3, strict=True)]
    best = None
    for T in cands:
        d, _ = tree.query((cloud - T[:3, 3]) @ T[:3, :3])
        inl = d < INLIER_M
        fit = float(inl.mean())
        rmse = float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else float("nan")
        v = free_space_violation(T, M, cams, depths) if len(cams) else 0.0
        v += penetration(T, M, hulls)
        key = fit - FSV_WEIGHT * v
        if best is None or key > best[0]:
            best = (key, T, fit, rmse, v)
    _, T, fit, rmse, v = best
    return T, fit, rmse, v


# --- the pipeline --------------------------------------------------------------------------


def _home_data(scene: Scene) -> mujoco.MjData:
    d = mujoco.MjData(scene.model)
    mujoco.mj_resetDataKeyframe(scene.model, d, scene.model.key("home").id)
    mujoco.mj_forward(scene.model, d)
    return d


def estimate_object_pose(
    scene_or_task,
    cell=None,
    seed: int = 0,
    data: mujoco.MjData | None = None,
    rig: CameraRig | None = None,
    noise: bool = True,
    depths: list | None = None,
) -> PoseEstimate:
    """The object's pose from the cell's depth cameras (module doc). scene_or_task: a
    twin.scene.Scene, a Task, or a built-in name / path (composed with `cell`, default the
    cell config in use); data: the state to look at (default: the home keyframe, the object at
    its initial pose); seed: the noise's; rig: a CameraRig to reuse (closed by its owner);
    noise=False: exact depth (for checks); depths: the images themselves [m] (H, W), one per
    camera of the cell in its order (real cameras: twin.depth_files), instead of rendering
    them; the expected depth of the known cell is rendered from the same cameras."""
    t_start = time.perf_counter()
    scene = scene_or_task if isinstance(scene_or_task, Scene) else build_scene(scene_or_task, cell)
    data = _home_data(scene) if data is None else data
    own = rig is None
    rig = CameraRig(scene) if own else rig
    try:
        if depths is None:
            depths = rig.depth_images(data, seed, noise)
        elif len(depths) != len(rig.cameras):
            raise ValueError(f"{len(depths)} depth images for {len(rig.cameras)} cameras")
        depths = [np.asarray(z, np.float32) for z in depths]
        for cam, z in zip(rig.cameras, depths, strict=True):
            if z.shape != (cam.height, cam.width):
                raise ValueError(f"camera '{cam.name}': a depth image of {z.shape[1]} x "
                                 f"{z.shape[0]} px, the camera has {cam.width} x "
                                 f"{cam.height}")  # fmt: skip
        expected = [rig.depth(data, cam, hide_object=True) for cam in rig.cameras]
        t_render = time.perf_counter()
        clouds, masks, views = {}, {}, []
        for cam, z, ze in zip(rig.cameras, depths, expected, strict=True):
            m = segment(z, ze, cam)
            masks[cam.name] = m
            zs = smooth_depth(z, m, cam) if SMOOTH_PX > 0 else z
            P = backproject(zs, cam)[m & (zs > 0)]
            clouds[cam.name] = P
            views.append(P)
        fused = largest_cluster(voxel_down(np.concatenate(views)))
        clouds["object"] = fused
        t_seg = time.perf_counter()
        if len(fused) < 10:
            raise RuntimeError(
                f"{scene.task.name}: the cameras see {len(fused)} points of the object"
            )
        M, Nm = model_points(scene.task)
        hulls = static_hulls(scene, data)
        c = fused.mean(0)
        w = np.array([len(clouds[cam.name]) for cam in rig.cameras], float)
        to_c = [(c - cam.T_world_cam[:3, 3]) / np.linalg.norm(c - cam.T_world_cam[:3, 3])
                for cam in rig.cameras]  # fmt: skip
        view = (w[:, None] * np.array(to_c)).sum(0)
        rays = view_rays(fused, rig.cameras, [clouds[cam.name] for cam in rig.cameras])
        T, fit, rmse, fsv = register(
            fused, M, Nm, rig.cameras, depths, seed=seed, hulls=hulls, view_dir=view, rays=rays
        )
        T, lift = rest_on(T, M, hulls)
        t_end = time.perf_counter()
    finally:
        if own:
            rig.close()
    return PoseEstimate(
        T_world_object=T,
        fitness=fit,
        clouds=clouds,
        rmse_m=rmse,
        free_space_violation=fsv,
        lift_m=lift,
        masks=masks,
        depths={c.name: z for c, z in zip(rig.cameras, depths, strict=True)},
        timings_s={
            "render": t_render - t_start,
            "segment": t_seg - t_render,
            "register": t_end - t_seg,
            "total": t_end - t_start,
        },
    )


# --- evaluation ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Symmetry:
    """The rotations about its body origin that map an object's surface onto itself."""

    rotations: tuple  #: discrete ones (3, 3), the identity first
    axis: np.ndarray | None = None  #: (3,) a continuous symmetry's axis (body frame), if any


def object_symmetries(task: Task, tol_m: float = 0.0006) -> Symmetry:
    """The object's symmetries, found numerically: rotations about its principal axes and its
    body axes by 360/n deg (n = 2, 3, 4, 6) that move its dense surface samples less than
    tol_m (mean distance to the unmoved samples, above the sampling's own floor); an axis
    is continuous when 10, 45 and 90 deg rotations about it all pass."""
    P, _ = model_points(task, n=12000, seed=1)
    Q, _ = model_points(task, n=12000, seed=2)
    tree = cKDTree(P)
    floor = float(tree.query(Q)[0].mean())
    c = P - P.mean(0)
    _, vecs = np.linalg.eigh(c.T @ c)
    axes = [np.eye(3)[i] for i in range(3)] + [vecs[:, i] for i in range(3)]
    uniq: list[np.ndarray] = []
    for a in axes:
        if all(abs(a @ b) < 0.99 for b in uniq):
            uniq.append(a / np.linalg.norm(a))

    def holds(R) -> bool:
        return float(tree.query(Q @ R.T)[0].mean()) < floor + tol_m

    rots = [np.eye(3)]
    axis = None
    for a in uniq:
        if axis is None and all(
            holds(Rotation.from_rotvec(a * np.radians(g)).as_matrix()) for g in (10, 45, 90)
        ):
            axis = a
        for n in (2, 3, 4, 6):
            for k in range(1, n):
                R = Rotation.from_rotvec(a * 2 * np.pi * k / n).as_matrix()
                if all(np.linalg.norm(R - S) > 1e-3 for S in rots) and holds(R):
                    rots.append(R)
    return Symmetry(rotations=tuple(rots), axis=axis)


def pose_errors(
    T_est: np.ndarray, T_true: np.ndarray, sym: Symmetry | None = None
) -> tuple[float, float]:
    """(position [m], rotation [deg]) error of an estimate, the rotation modulo the object's
    symmetries (a continuous axis: the angle between the estimated and the true axis, or its
    supplement where a discrete symmetry flips the axis)."""
    e_pos = float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))
    Rt, Re = T_true[:3, :3], T_est[:3, :3]
    rots = sym.rotations if sym is not None else (np.eye(3),)

    def ang(R) -> float:
        return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))

    if sym is not None and sym.axis is not None:
        a = sym.axis
        e = float(np.degrees(np.arccos(np.clip((Rt @ a) @ (Re @ a), -1, 1))))
        flips = any(S @ a @ a < -0.99 for S in rots)
        return e_pos, min(e, 180.0 - e) if flips else e
    return e_pos, min(ang(Rt.T @ Re @ S) for S in rots)
