"""Grasp data set: procedural objects, surface clouds, geometric labels, physics subset.

Per object the record holds (object frame, grasp frame of docs/frames.md §3):
cloud (n_cloud, 3) [m]; T (M, 4, 4) labelled grasps; y (M,) geometric label; w (M,) pre-grasp
opening [m]; kind (M,) 0 = antipodal candidate, 1 = perturbed positive (hard negative pool).
Generated records are cached under data/cache/ (git-ignored), keyed by the config.
"""

from __future__ import annotations

import hashlib
import json
import pickle
import time
from dataclasses import asdict, dataclass
from multiprocessing import Pool

import numpy as np

from link.resources import work_dir

from .labels import GraspLabeler, antipodal_candidates
from .objects import GraspObject, make_family_set
from .physics import PhysicsChecker

CACHE = work_dir() / "data" / "cache"  #: the training data cache (link.resources.work_dir)


@dataclass(frozen=True)
class DataConfig:
    n_train: int = 240  #: training instances
    n_test: int = 30  #: held-out instances (different seeds, same families)
    seed: int = 0
    n_candidates: int = 2500  #: antipodal candidates per object
    max_pos: int = 500  #: positives kept per object
    max_neg: int = 400  #: antipodal negatives kept per object
    n_perturb: int = 400  #: perturbed positives (labelled) per object
    n_cloud: int = 2048  #: surface points per object
    physics_objects: int = 60  #: training objects re-checked in physics
    physics_pos: int = 10  #: geometric positives per physics object
    physics_neg: int = 5  #: geometric negatives per physics object
    families: int = 2  #: version of the family size ranges in objects.py (2: brick
    #: thickness to 45 mm, bridge legs to 45 mm, so the built-in task objects' sizes are in range)

    def key(self) -> str:
        return hashlib.sha1(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:10]


def perturb(T: np.ndarray, rng: np.random.Generator, sig_t: float, sig_deg: float) -> np.ndarray:
    """Random SE(3) perturbations of T (M, 4, 4) about each grasp's TCP."""
    from scipy.spatial.transform import Rotation

    M = len(T)
    rv = rng.normal(size=(M, 3)) * np.deg2rad(sig_deg)
    dR = Rotation.from_rotvec(rv).as_matrix()
    out = T.copy()
    tcp = T[:, :3, 3] + T[:, :3, 2] * 0.19
    out[:, :3, :3] = dR @ T[:, :3, :3]
    out[:, :3, 3] = tcp + rng.normal(size=(M, 3)) * sig_t - out[:, :3, 2] * 0.19
    return out


def object_record(obj: GraspObject, cfg: DataConfig, seed: int, physics: bool) -> dict:
    """Cloud, labelled grasps and (optionally) a physics subset for one object."""
    rng = np.random.default_rng(seed)
    cloud, _ = obj.sample_surface(cfg.n_cloud, rng)
    lab = GraspLabeler(obj)
    T = antipodal_candidates(obj, cfg.n_candidates, rng)
    L = lab.label(T)
    pos = np.flatnonzero(L.ok)
    neg = np.flatnonzero(~L.ok)
    pos = rng.permutation(pos)[: cfg.max_pos]
    neg = rng.permutation(neg)[: cfg.max_neg]
    Ts, ys, ws, kinds = [T[pos], T[neg]], [L.ok[pos], L.ok[neg]], [L.width_pre[pos]], []
    ws.append(L.width_pre[neg])
    kinds += [np.zeros(len(pos), int), np.zeros(len(neg), int)]
    if len(pos):
        src = T[rng.choice(pos, size=cfg.n_perturb)]
        Tp = perturb(src, rng, 0.012, 12.0)
        Lp = lab.label(Tp)
        Ts.append(Tp)
        ys.append(Lp.ok)
        ws.append(Lp.width_pre)
        kinds.append(np.ones(len(Tp), int))
    rec = {
        "name": obj.name,
        "family": obj.family,
        "cloud": cloud.astype(np.float32),
        "T": np.concatenate(Ts).astype(np.float32),
        "y": np.concatenate(ys),
        "w": np.concatenate(ws).astype(np.float32),
        "kind": np.concatenate(kinds),
    }
    if physics:
        pc = PhysicsChecker(obj)
        p_sel = pos[: cfg.physics_pos]
        n_sel = rng.permutation(neg)[: cfg.physics_neg]
        rp = pc.check(T[p_sel], L.width_pre[p_sel])
        rn = pc.check(T[n_sel], L.width_pre[n_sel])
        rec["physics_pos"] = np.array([r.ok for r in rp], bool)
        rec["physics_neg"] = np.array([r.ok for r in rn], bool)
        rec["physics_neg_reason"] = L.reason[n_sel]
    return rec


def _job(args):
    obj, cfg, seed, physics = args
    return object_record(obj, cfg, seed, physics)


def objects(cfg: DataConfig) -> tuple[list[GraspObject], list[GraspObject]]:
    """Training and held-out instances (disjoint seed streams)."""
    train = make_family_set(cfg.n_train, cfg.seed, prefix="train")
    test = make_family_set(cfg.n_test, cfg.seed + 10_000, prefix="test")
    return train, test


def generate(cfg: DataConfig, workers: int = 2, log=print) -> dict:
    """Build (or load from the cache) the data set {'train': [...], 'test': [...]}."""
    path = CACHE / f"grasp_data_{cfg.key()}.pkl"
    if path.exists():
        log(f"data: cached {path}")
        with open(path, "rb") as f:
            return pickle.load(f)
    t0 = time.time()
    train, test = objects(cfg)
    ss = np.random.SeedSequence(cfg.seed + 1).generate_state(len(train) + len(test))
    jobs = [(o, cfg, int(ss[i]), i < cfg.physics_objects) for i, o in enumerate(train)]
    jobs += [(o, cfg, int(ss[len(train) + i]), False) for i, o in enumerate(test)]
    out = []
    with Pool(workers) as pool:
        for i, rec in enumerate(pool.imap(_job, jobs, chunksize=2)):
            out.append(rec)
            if (i + 1) % 20 == 0 or i + 1 == len(jobs):
                npos = sum(int(r["y"].sum()) for r in out)
                log(
                    f"data: {i + 1}/{len(jobs)} objects, {npos} positives, {time.time() - t0:.0f} s"
                )
    data = {"train": out[: len(train)], "test": out[len(train) :], "config": asdict(cfg)}
    data["gen_s"] = time.time() - t0
    CACHE.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        pickle.dump(data, f)
    return data


def label_precision(data: dict) -> dict:
    """Precision of the geometric labels under physics on the re-checked subset."""
    pp = np.concatenate([r["physics_pos"] for r in data["train"] if "physics_pos" in r])
    pn = np.concatenate([r["physics_neg"] for r in data["train"] if "physics_neg" in r])
    return {
        "n_pos_checked": int(len(pp)),
        "precision": float(pp.mean()) if len(pp) else float("nan"),
        "n_neg_checked": int(len(pn)),
        "neg_physics_ok": float(pn.mean()) if len(pn) else float("nan"),
    }
