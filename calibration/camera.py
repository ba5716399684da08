"""Camera extrinsics: T_world_camera of a depth camera from a sphere that one arm holds.

`python -m calibration camera NAME --arm ARM` (docs/calibration.md, section 3). The pose
of a camera in the cell config (`cameras.<name>.pos/quat`, twin.camera_section) is measured
like the base-to-base registration (calibration.register): paired points, here the target's
centre in the camera's optical frame (from its depth image) and in the world (from the arm's
forward kinematics), give T_world_camera by Kabsch + RANSAC, with its refusals (too few
points, collinear, coplanar), residuals and the bootstrap uncertainty.

The target (TARGET): a matte sphere of radius 35 mm whose centre is 0.30 m along the flange's
z axis (a stem fixed to the flange; the gripper's fingertips end at 0.215 m, so the ball
clears them by 50 mm). A sphere looks the same from every direction, so its centre is found
without knowing its orientation, from every pixel of its visible cap; at 0.55-0.85 m a 70 mm
ball covers 18-28 px of radius (800-2500 depth pixels), many times the D435's 0.5 px
lateral noise, and it is small enough to carry over the table. The arm points the stem at the
camera (or close to it), so the gripper stands behind the ball as the camera sees it.

The poses (plan_poses): candidate centres on a grid in the camera's view (depths DEPTHS
along the optical axis x image positions GRID_U x GRID_V, MIN_HEIGHT_M above the table),
each kept when the arm reaches it (analytic IK, the branch nearest home, the stem at the
camera or tilted TILT_DEG four ways, each at four rolls), the arms and the ball are free of
collision (the planner's MuJoCo check, the ball's distance to every geom), rays from the
camera reach the ball's front and the ball's image lies inside the image with a margin;
N_POSES of them spread by farthest-point sampling (a volume: three depths). On the twin the
arm is set to each configuration (a state set, nothing is streamed); the moves between them
are not planned.

At each pose (detect): the camera's depth image (the twin: rendered, the D435 noise model,
seeded), the target's pixels segmented against the expected depth of the cell without the
target, rendered from the camera pose believed at that step (twin.perceive_cameras.segment:
nearer by 3.5 axial sigma), limited to a window around where the believed pose projects the
target, and a sphere of the known radius fitted to them (candidate centres one radius behind
the points along their rays, the one most points agree with, then Gauss-Newton with Tukey
weights on the points that face the camera within 60 deg). Two passes: the first segments
against the cell rendered from the configured pose (a wide window: that pose may be off by
a few centimetres and degrees), the second against the cell rendered from the first pass's
solution; the second pass's centres give the result.

Refusals (CameraCalibrationError, one line naming the camera): the target not seen at a
pose (fewer than MIN_PIXELS pixels on the fitted sphere), fewer than MIN_DETECTIONS poses,
the registration's own refusals, or an RMS residual over MAX_RMS_M.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import mujoco
import numpy as np

from calibration.register import Registration, RegistrationError, register
from calibration.rigid import rot_deg
from twin.camera_section import CameraConfig, camera_quat_mujoco
from twin.cameras import CameraRig, apply_depth_noise, backproject, rms_axial_error
from twin.cell import CellConfig
from twin.perceive_cameras import segment
from twin.scene import Scene, build_spec

TASK = "cup"  #: the task composed with the cell (its object stays where the task puts it)
TARGET_BODY = "calibration_target"


@dataclass(frozen=True)
class Target:
    """The calibration sphere: its radius and its centre in the arm's flange frame."""

    radius: float = 0.035  #: [m]
    offset: tuple = (0.0, 0.0, 0.30)  #: [m] centre in the flange (tool0) frame


TARGET = Target()
DEPTHS = (0.55, 0.70, 0.85)  #: [m] candidate centres' depths along the optical axis
GRID_U = (0.15, 0.38, 0.62, 0.85)  #: candidate image columns (fractions of the width)
GRID_V = (0.12, 0.3, 0.48, 0.66)  #: and rows (fractions of the height)
MIN_HEIGHT_M = 0.10  #: [m] candidate centres at least this far above the table top
N_POSES = 10
ROLLS_DEG = (0.0, 90.0, 180.0, 270.0)  #: rolls about the stem tried by the IK
TILT_DEG = 35.0  #: and tilts of the stem away from the line to the camera
CLEARANCE_M = 0.02  #: [m] the ball's clearance from every other geom
IMAGE_MARGIN_PX = 40  #: the ball's image stays this far inside the image's border
PRIOR_M, PRIOR_DEG = 0.05, 5.0  #: the configured pose is trusted to this (first window)
MIN_PIXELS = 150  #: a detection needs this many pixels on the fitted sphere
MIN_DETECTIONS = 8
OUTLIER_M = 0.006  #: [m] registration: a pair farther than this is an outlier
MAX_RMS_M = 0.002  #: [m] refused when the RMS residual of the inliers exceeds this
FACING_COS = 0.5  #: the fit uses the points whose normal is within 60 deg of their ray
PASSES = 2


class CameraCalibrationError(ValueError):
    """The camera's pose cannot be measured from these images (the message says why)."""


# --- the twin with the target ---------------------------------------------------------------


@dataclass
class TargetScene:
    """The cell composed with the target ball (a mocap body, placed where the arm's flange
    puts it: the last body and the last geom, so the cell's indices are build_scene's)."""

    scene: Scene
    arm: str
    target: Target
    geom: int  #: the ball's geom id
    body: int  #: its body id
    mocap: int  #: its mocap index
    data: mujoco.MjData

    @property
    def model(self) -> mujoco.MjModel:
        return self.scene.model

    def set_pose(self, q) -> np.ndarray:
        """Both arms at home, `arm` at q (6,) [rad], the ball on its flange; returns the ball's
        centre in the world (the forward kinematics of this model)."""
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
        d.qpos[self.scene.arms[self.arm].qpos] = np.asarray(q, float)
        mujoco.mj_kinematics(m, d)
        c = self.flange_point(d)
        d.mocap_pos[self.mocap] = c
        mujoco.mj_forward(m, d)
        return c

    def flange_point(self, d: mujoco.MjData) -> np.ndarray:
        s = self.scene.arms[self.arm].flange_site
        return d.site_xpos[s] + d.site_xmat[s].reshape(3, 3) @ np.asarray(self.target.offset)

    def set_camera(self, cam: CameraConfig) -> None:
        """Move the model's camera `depth/<cam.name>` to cam.T_world_cam."""
        cid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, f"depth/{cam.name}")
        self.model.cam_pos[cid] = cam.T_world_cam[:3, 3]
        self.model.cam_quat[cid] = camera_quat_mujoco(cam)


def target_scene(cell: CellConfig, arm: str, target: Target = TARGET) -> TargetScene:
    """The cell (composed with TASK as twin.scene.build_scene does) plus the target ball."""
    from twin.scene import build_scene

    ref = build_scene(TASK, cell)  # the indices; the ball goes after everything
    spec = build_spec(ref.task, cell)
    body = spec.worldbody.add_body(name=TARGET_BODY, mocap=True)
    body.add_geom(
        name=TARGET_BODY, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[target.radius, 0, 0],
        rgba=[0.9, 0.9, 0.85, 1.0], contype=0, conaffinity=0, density=0,
    )  # fmt: skip
    spec.add_key(name="home")
    m = spec.compile()
    if m.nbody != ref.model.nbody + 1 or m.ngeom != ref.model.ngeom + 1:
        raise RuntimeError("the target ball shifted the cell's indices")
    key = m.key("home").id
    m.key_qpos[key] = ref.model.key("home").qpos
    m.key_ctrl[key] = ref.model.key("home").ctrl
    b = m.body(TARGET_BODY).id
    scene = dataclasses.replace(ref, model=m)
    return TargetScene(
        scene=scene, arm=arm, target=target, geom=m.geom(TARGET_BODY).id, body=b,
        mocap=int(m.body_mocapid[b]), data=mujoco.MjData(m),
    )  # fmt: skip


def camera_of(cell: CellConfig, name: str) -> CameraConfig:
    for cam in cell.cameras:
        if cam.name == name:
            return cam
    names = ", ".join(c.name for c in cell.cameras)
    raise CameraCalibrationError(f"no camera '{name}' in {cell.path} (cameras: {names})")


class _Hidden:
    """Geoms left out of the rendering (alpha 0, as CameraRig does for the object)."""

    def __init__(self, model, geoms):
        self.m, self.g = model, np.asarray(geoms, int).ravel()

    def __enter__(self):
        self.alpha = self.m.geom_rgba[self.g, 3].copy()
        self.m.geom_rgba[self.g, 3] = 0.0

    def __exit__(self, *exc):
        self.m.geom_rgba[self.g, 3] = self.alpha


class TwinCamera:
    """The camera of the twin whose cell config says where it really is (twin_cell): renders
    its depth with the D435 noise model, the arm at q holding the ball. The solver sees only
    the images this returns."""

    def __init__(self, twin_cell: CellConfig, name: str, arm: str, target: Target = TARGET,
                 seed: int = 0, hide_target: bool = False):  # fmt: skip
        self.ts = target_scene(twin_cell, arm, target)
        self.cam = camera_of(twin_cell, name)
        self.rig = CameraRig(self.ts.scene, cameras=[self.cam])
        self.seed, self.hide_target, self.shots = seed, hide_target, 0

    def __call__(self, q) -> np.ndarray:
        self.ts.set_pose(q)
        hide = [self.ts.geom] if self.hide_target else []
        with _Hidden(self.ts.model, hide):
            z = self.rig.depth(self.ts.data, self.cam)
        rng = np.random.default_rng([self.seed, self.shots])
        self.shots += 1
        return apply_depth_noise(z, self.cam, rng)

    def close(self) -> None:
        self.rig.close()


# --- poses ----------------------------------------------------------------------------------


def _project(cam: CameraConfig, T_world_cam: np.ndarray, p_world) -> tuple[np.ndarray, float]:
    """(pixel (u, v), depth z [m]) of a world point."""
    T = np.linalg.inv(T_world_cam)
    p = T[:3, :3] @ p_world + T[:3, 3]
    return np.array([cam.fx * p[0] / p[2] + cam.cx, cam.fy * p[1] / p[2] + cam.cy]), float(p[2])


def _stem_frames(c_world, cam_pos, target: Target) -> list[np.ndarray]:
    """T_world_flange candidates that put the ball's centre at c_world with the stem (flange
    z) pointing at the camera or tilted from it by TILT_DEG (four ways), each at ROLLS_DEG."""
    d = np.asarray(cam_pos) - c_world
    d /= np.linalg.norm(d)
    h = np.cross([0.0, 0.0, 1.0], d)
    h = h / np.linalg.norm(h) if np.linalg.norm(h) > 1e-6 else np.array([1.0, 0.0, 0.0])
    v = np.cross(d, h)
    t = np.radians(TILT_DEG)
    dirs = [d] + [np.cos(t) * d + np.sin(t) * w for w in (h, -h, v, -v)]
    out = []
    for z in dirs:
        x0 = np.cross(h if abs(h @ z) < 0.9 else v, z)
        x0 /= np.linalg.norm(x0)
        for a in np.radians(ROLLS_DEG):
            x = np.cos(a) * x0 + np.sin(a) * np.cross(z, x0)
            R = np.column_stack([x, np.cross(z, x), z])
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, c_world - R @ np.asarray(target.offset)
            out.append(T)
    return out


def _visible(ts: TargetScene, cam: CameraConfig, c: np.ndarray) -> bool:
    """Rays from the camera reach the ball's front and four points around it unobstructed."""
    o = cam.T_world_cam[:3, 3]
    ray = (c - o) / np.linalg.norm(c - o)
    a = np.cross(ray, [0.0, 0.0, 1.0])
    a /= np.linalg.norm(a)
    b = np.cross(ray, a)
    r = ts.target.radius
    group = np.array([1, 1, 1, 0, 0, 0], np.uint8)  # the renderer's default geom groups
    gid = np.zeros(1, np.int32)
    for p in [c - r * ray] + [c + 0.7 * r * s * w - 0.7 * r * ray for w in (a, b) for s in (1, -1)]:
        v = p - o
        dist = np.linalg.norm(v)
        hit = mujoco.mj_ray(ts.model, ts.data, o, v / dist, group, True, ts.body, gid)
        if 0 <= hit < dist - 1e-4:
            return False
    return True


def _ball_clear(ts: TargetScene) -> bool:
    """The ball is CLEARANCE_M from every geom but its own arm's gripper's."""
    m, d = ts.model, ts.data
    gripper = [b for b in ts.scene.arms[ts.arm].body_ids if "/gripper/" in m.body(b).name]
    c = d.geom_xpos[ts.geom]
    for g in range(m.ngeom):
        if g == ts.geom or m.geom_bodyid[g] in gripper or m.geom_bodyid[g] == ts.scene.target_body:
            continue
        if m.geom_rgba[g, 3] == 0 and not (m.geom_contype[g] or m.geom_conaffinity[g]):
            continue
        if np.linalg.norm(d.geom_xpos[g] - c) > m.geom_rbound[g] + ts.target.radius + CLEARANCE_M:
            if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE:
                continue
        if mujoco.mj_geomDistance(m, d, ts.geom, g, CLEARANCE_M, None) < CLEARANCE_M:
            return False
    return True


def candidate_centres(cam: CameraConfig, depths=DEPTHS) -> np.ndarray:
    """(K, 3) [m] world points on the camera's grid (configured pose), MIN_HEIGHT_M or more
    above the table top."""
    T = cam.T_world_cam
    out = []
    for z in depths:
        for fv in GRID_V:
            for fu in GRID_U:
                x, y = (fu * cam.width - cam.cx) / cam.fx, (fv * cam.height - cam.cy) / cam.fy
                p = T[:3, :3] @ (z * np.array([x, y, 1.0])) + T[:3, 3]
                if p[2] >= MIN_HEIGHT_M:
                    out.append(p)
    return np.array(out).reshape(-1, 3)


def plan_poses(cell: CellConfig, camera: str, arm: str, n: int = N_POSES, target=TARGET,
               depths=DEPTHS, ts: TargetScene | None = None) -> list[np.ndarray]:  # fmt: skip
    """n joint configurations (6,) of `arm` that show the ball to the camera (module doc);
    fewer when fewer candidates pass."""
    from planner.kinematics.analytic import ik_analytic
    from planner.motion.collision import CellChecker

    cam = camera_of(cell, camera)
    ts = target_scene(cell, arm, target) if ts is None else ts
    checker = CellChecker(ts.scene)
    other = next(a for a in cell.arms if a != arm)
    home = cell.home(arm)
    T_base_world = np.linalg.inv(cell.T_world_base(arm))
    ok_c, ok_q = [], []
    for c in candidate_centres(cam, depths):
        uv, z = _project(cam, cam.T_world_cam, c)
        r_px = cam.fx * target.radius / z
        m = IMAGE_MARGIN_PX + r_px
        if not (m <= uv[0] <= cam.width - m and m <= uv[1] <= cam.height - m):
            continue
        Ts = np.array([T_base_world @ T for T in _stem_frames(c, cam.T_world_cam[:3, 3], target)])
        res = ik_analytic(Ts, np.tile(home, (len(Ts), 1)))
        qs = sorted(res.q[res.ok], key=lambda q: float(np.abs(q - home).max()))
        for q in qs:
            if checker.check({arm: q, other: cell.home(other)}):
                continue
            ts.set_pose(q)
            if _ball_clear(ts) and _visible(ts, cam, c):
                ok_c.append(c)
                ok_q.append(q)
                break
    if not ok_c:
        return []
    P = np.array(ok_c)
    pick = [int(np.argmin(np.linalg.norm(P - P.mean(0), axis=1)))]
    while len(pick) < min(n, len(P)):
        d = np.min(np.linalg.norm(P[:, None] - P[pick][None], axis=2), axis=1)
        pick.append(int(np.argmax(d)))
    return [ok_q[i] for i in pick]


# --- detection ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Detection:
    centre: np.ndarray  #: (3,) [m] the ball's centre in the optical frame
    pixels: int  #: pixels on the fitted sphere (used by the fit)
    rms: float  #: [m] RMS radial residual of the used points
    segmented: int  #: pixels segmented in the window


def fit_sphere(P: np.ndarray, radius: float, sigma: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """Centre (3,) of a sphere of known radius through the points P (N, 3) (optical frame,
    the camera at the origin), robustly (module doc); and the bool mask of the points used.
    sigma: [m] the points' noise (sets the inlier band)."""
    band = max(3.0 * sigma, 0.002)
    rays = P / np.linalg.norm(P, axis=1, keepdims=True)
    cands = P + radius * rays
    idx = rng.choice(len(P), min(300, len(P)), replace=False)
    best, best_n = cands[idx[0]], -1
    for c in cands[idx]:
        k = int(np.sum(np.abs(np.linalg.norm(P - c, axis=1) - radius) < band))
        if k > best_n:
            best, best_n = c, k
    c = best.copy()
    used = np.zeros(len(P), bool)
    for it in range(30):
        v = P - c
        dist = np.linalg.norm(v, axis=1)
        e = dist - radius
        facing = -np.einsum("ij,ij->i", v, rays) / np.maximum(dist, 1e-9) > FACING_COS
        if facing.sum() < 10:
            used = facing & False
            break
        s = band if it < 3 else max(1.4826 * np.median(np.abs(e[facing])) * 4.685, 0.001)
        w = np.where(facing & (np.abs(e) < s), (1 - (e / s) ** 2) ** 2, 0.0)
        used = w > 0
        if used.sum() < 10:
            break
        J = -v / dist[:, None]
        H = (J * w[:, None]).T @ J + 1e-12 * np.eye(3)
        step = -np.linalg.solve(H, (J * w[:, None]).T @ e)
        c = c + step
        if np.linalg.norm(step) < 1e-7:
            break
    return c, used


def detect(depth: np.ndarray, expected: np.ndarray, cam: CameraConfig, predicted_cam: np.ndarray,
           window_px: float, radius: float, rng) -> Detection:  # fmt: skip
    """The ball in a depth image: pixels nearer than the expected cell (twin.perceive_cameras
    .segment) within window_px of where predicted_cam (3,) [m, optical frame] projects, and
    the sphere fitted to them."""
    mask = segment(depth, expected, cam)
    pc = np.asarray(predicted_cam, float)
    u0, v0 = cam.fx * pc[0] / pc[2] + cam.cx, cam.fy * pc[1] / pc[2] + cam.cy
    vv, uu = np.mgrid[0 : cam.height, 0 : cam.width]
    mask &= np.hypot(uu + 0.5 - u0, vv + 0.5 - v0) <= window_px
    P = backproject(depth, cam, world=False)[mask]
    n_seg = len(P)
    if n_seg < MIN_PIXELS:
        return Detection(np.full(3, np.nan), 0, float("nan"), n_seg)
    sigma = rms_axial_error(float(np.median(P[:, 2])), cam) if cam.noise else 0.001
    c, used = fit_sphere(P, radius, sigma, rng)
    e = np.linalg.norm(P[used] - c, axis=1) - radius
    rms = float(np.sqrt(np.mean(e**2))) if used.any() else float("nan")
    return Detection(c, int(used.sum()), rms, n_seg)


# --- the calibration ------------------------------------------------------------------------


@dataclass
class CameraCalibration:
    camera: str
    arm: str
    reg: Registration  #: T_world_camera = reg.T (p_world = R p_cam + t)
    T_configured: np.ndarray  #: (4, 4) the cell config's pose before
    poses: list  #: (6,) the arm's configurations
    P_world: np.ndarray  #: (N, 3) [m] the ball's centres by the forward kinematics
    P_cam: np.ndarray  #: (N, 3) [m] and detected in the optical frame
    detections: list  #: the final pass's Detection per pose
    passes: list = field(default_factory=list)  #: (4, 4) solution of each pass

    @property
    def T_world_cam(self) -> np.ndarray:
        return self.reg.T

    @property
    def correction(self) -> tuple[float, float]:
        """(|dpos| [m], rotation [deg]) from the configured pose to the measured one."""
        a, b = self.T_configured, self.T_world_cam
        return float(np.linalg.norm(b[:3, 3] - a[:3, 3])), rot_deg(b[:3, :3] @ a[:3, :3].T)


def _window(cam: CameraConfig, z: float, radius: float, err_m: float, err_deg: float) -> float:
    """[px] the image radius within which the ball lies when the believed camera pose is off
    by err_m and err_deg."""
    return cam.fx * (radius + err_m + z * np.radians(err_deg)) / z + 6


def calibrate_camera(
    cell: CellConfig,
    camera: str,
    arm: str,
    observe,
    poses=None,
    target: Target = TARGET,
    seed: int = 0,
    bootstrap: int = 400,
    max_rms_m: float = MAX_RMS_M,
    log=None,
) -> CameraCalibration:
    """T_world_camera of the cell config's camera `camera` (module doc). observe(q) -> the
    camera's depth image [m] (H, W) with `arm` at q holding the target; poses: the arm's
    configurations (default plan_poses). Raises CameraCalibrationError."""
    cam = camera_of(cell, camera)
    ts = target_scene(cell, arm, target)
    if poses is None:
        poses = plan_poses(cell, camera, arm, target=target, ts=ts)
    poses = [np.asarray(q, float) for q in poses]
    if len(poses) < MIN_DETECTIONS:
        raise CameraCalibrationError(
            f"camera {camera}: {len(poses)} target poses, need at least {MIN_DETECTIONS} "
            "(spread over a volume in the camera's view)"
        )
    rig = CameraRig(ts.scene, cameras=[cam])
    rng = np.random.default_rng(seed)
    try:
        depths, P_world = [], []
        for q in poses:
            P_world.append(ts.set_pose(q))
            depths.append(np.asarray(observe(q), np.float32))
            if depths[-1].shape != (cam.height, cam.width):
                raise CameraCalibrationError(
                    f"camera {camera}: a depth image of {depths[-1].shape[::-1]} px, the "
                    f"camera has {cam.width} x {cam.height}"
                )
        P_world = np.array(P_world)
        believed = cam
        passes, reg, dets = [], None, []
        for k in range(PASSES):
            ts.set_camera(believed)
            err = (PRIOR_M, PRIOR_DEG) if k == 0 else (0.01, 0.5)
            dets = []
            for i, (q, z) in enumerate(zip(poses, depths, strict=True)):
                ts.set_pose(q)
                with _Hidden(ts.model, [ts.geom]):
                    expected = rig.depth(ts.data, believed)
                Tinv = np.linalg.inv(believed.T_world_cam)
                pc = Tinv[:3, :3] @ P_world[i] + Tinv[:3, 3]
                win = _window(cam, pc[2], target.radius, *err)
                det = detect(z, expected, cam, pc, win, target.radius, rng)
                if det.pixels < MIN_PIXELS:
                    raise CameraCalibrationError(
                        f"camera {camera}: the target is not seen at pose {i + 1} "
                        f"({det.pixels} pixels on a {target.radius * 1000:.0f} mm sphere, "
                        f"{det.segmented} segmented near where it should be; need "
                        f"{MIN_PIXELS})"
                    )
                dets.append(det)
            P_cam = np.array([d.centre for d in dets])
            try:
                reg = register(P_cam, P_world, outlier_m=OUTLIER_M, bootstrap=bootstrap, seed=seed)
            except RegistrationError as e:
                raise CameraCalibrationError(f"camera {camera}: {e}") from None
            passes.append(reg.T)
            if log is not None:
                dp = np.linalg.norm(reg.T[:3, 3] - believed.T_world_cam[:3, 3])
                log(f"pass {k + 1}: RMS {reg.rms * 1000:.2f} mm, moved {dp * 1000:.1f} mm")
            believed = dataclasses.replace(cam, T_world_cam=reg.T)
    finally:
        rig.close()
    if reg.rms > max_rms_m:
        raise CameraCalibrationError(
            f"camera {camera}: RMS residual {reg.rms * 1000:.2f} mm over the "
            f"{max_rms_m * 1000:.1f} mm limit (the target's offset, the arm's kinematics or "
            "the camera's intrinsics disagree with the images)"
        )
    return CameraCalibration(camera, arm, reg, cam.T_world_cam, poses, P_world, P_cam, dets,
                             passes)  # fmt: skip
