"""The plan file (docs/files.md section 3): what the planner writes and the executor reads.

`plan.json` is self-describing and readable; the 500 Hz trajectories sit in a sibling
`plan.npz` (same stem). Both are written atomically (temp file + rename), the .npz first, so
a reader never sees a JSON pointing at a missing or partial array file.

Timeline: phases run one after another (phase k starts at `t0` of phase k). A motion phase
moves the arms it names along its own sampled trajectory (t relative to the phase start,
500 Hz, last sample exactly at the end); arms not named hold their last setpoint. A grip or
release phase commands the named arm's gripper and waits until the width is reached or the
object is held.
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from link.protocol import PERIOD_S
from twin.files import atomic_write

PLAN_VERSION = 2
MOTION_KINDS = ("move", "approach", "retreat", "lift")
GRIPPER_KINDS = ("grip", "release")
KINDS = MOTION_KINDS + GRIPPER_KINDS
ARMS = ("left", "right")
SAMPLE_DT = PERIOD_S  #: [s] trajectory sampling period: the protocol's 2 ms (500 Hz)
#: what a gripper phase is for: "open" (before a grasp), "pick" / "regrasp" / "repick"
#: (grips: the first, the receiving arm's at a handover, picking up again what was set
#: down), "handover" / "setdown" / "place" (releases: at a handover, in an intermediate pose
#: on a support, at the target); metrics and the executor find the phases by these
STAGES = ("open", "pick", "regrasp", "repick", "handover", "setdown", "place")


class PlanError(ValueError):
    """A plan file that cannot be used; str() is one line naming the file and the problem."""


@dataclass
class Phase:
    name: str  #: human-readable, e.g. "left home -> pre-pick"
    kind: str  #: one of KINDS
    arms: tuple[str, ...]  #: arms this phase drives
    t0: float = 0.0  #: [s] start time in the plan (filled by Plan.finalize)
    t: np.ndarray | None = None  #: (T,) [s] sample times relative to t0 (motion phases)
    q: dict[str, np.ndarray] = field(default_factory=dict)  #: arm -> (T, 6) [rad]
    qd: dict[str, np.ndarray] = field(default_factory=dict)  #: arm -> (T, 6) [rad/s]
    #: [m] release: opening to reach; grip: expected opening once closed on the object
    width: float | None = None
    force: float | None = None  #: [N] grip force (grip phases)
    stage: str | None = None  #: gripper phases: one of STAGES
    #: grip phases: the object's pose in the grasp frame once gripped (4, 4), where physics
    #: showed the grip leaves it (a settled tuple, planner.settle); None: where the gripper
    #: closes on it as planned
    T_grasp_object: np.ndarray | None = None

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if self.t is not None and len(self.t) else 0.0

    @property
    def is_motion(self) -> bool:
        return self.kind in MOTION_KINDS


@dataclass
class Plan:
    task: str  #: task name
    task_hash: str  #: sha256 of the task file text
    seed: int
    settings: dict  #: planner settings (mode, k, M, N, ...)
    key_poses: dict[str, np.ndarray]  #: "pk","ho","rg","pl" -> (4, 4) T_world_grasp
    key_configs: dict[str, dict[str, np.ndarray]]  #: key -> arm -> (6,) [rad]
    q_start: dict[str, np.ndarray]  #: arm -> (6,) [rad] configuration at t = 0
    phases: list[Phase]
    scores: dict = field(default_factory=dict)  #: confidence, energies, ...
    metrics: dict = field(default_factory=dict)  #: docs/metrics.md metrics of this plan
    roles: dict = field(default_factory=lambda: {"holding": "left", "receiving": "right"})
    task_path: str = ""  #: the task file the plan was made for (absolute, resolved)
    #: key configuration -> "selection" (the selection's, refined on the model) or "motion"
    #: (solved by motion: the selection gave none, or a fallback below)
    config_sources: dict = field(default_factory=dict)
    #: where motion deviated from the chosen tuple, in plan order: {"what", "reason"}
    fallbacks: list = field(default_factory=list)
    #: (4, 4) T_world_object where a composite plan sets the object down between its parts
    #: (a placement: one pose), in order; empty for a plan in one part
    intermediate: list = field(default_factory=list)
    version: int = PLAN_VERSION
    source: Path | None = field(default=None, compare=False)  #: file it was read from

    def finalize(self) -> Plan:
        """Set each phase's start time from the durations before it."""
        t = 0.0
        for ph in self.phases:
            ph.t0 = t
            t += ph.duration
        return self

    @property
    def duration(self) -> float:
        return sum(ph.duration for ph in self.phases)

    def phase_index(self, kind: str, stage: str) -> int:
        """Index of the first phase of this kind and stage (e.g. "grip", "pick")."""
        for i, ph in enumerate(self.phases):
            if ph.kind == kind and ph.stage == stage:
                return i
        raise PlanError(f"{self.source or 'plan'}: no {kind} phase of stage '{stage}'")

    def q_end(self) -> dict[str, np.ndarray]:
        q = {a: np.asarray(v, float).copy() for a, v in self.q_start.items()}
        for ph in self.phases:
            for a, qa in ph.q.items():
                q[a] = qa[-1].copy()
        return q


def task_hash(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def plan_task(plan: Plan):
    """The task the plan was made for, loaded from the file the plan names (its path, else
    the built-in task of its name), refused when the file changed since planning.

    Every consumer (executor, recorder, twin, benchmark) loads the task through this, so all
    of them see the same file. Raises PlanError (one line)."""
    from twin.task import TaskError, load_task

    src = plan.task_path or plan.task
    try:
        task = load_task(src)
    except TaskError as e:
        raise PlanError(f"{plan.source or 'plan'}: its task cannot be loaded ({e})") from None
    if task_hash(task.spec_xml) != plan.task_hash:
        raise PlanError(
            f"{plan.source or 'plan'}: task file {task.path} changed since the plan was made "
            "(hash differs); plan it again"
        )
    return task


def _arr(x) -> list:
    return np.asarray(x, float).tolist()


def write_plan(plan: Plan, path: str | Path) -> Path:
    """Write plan.json + plan.npz atomically. Returns the JSON path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plan.finalize()
    npz_path = path.with_suffix(".npz")
    arrays, phases = {}, []
    for i, ph in enumerate(plan.phases):
        if ph.kind not in KINDS:
            raise PlanError(f"{path}: phase {i} '{ph.name}' has unknown kind '{ph.kind}'")
        entry = {"name": ph.name, "kind": ph.kind, "arms": list(ph.arms), "t0": ph.t0}
        if ph.is_motion:
            key = f"p{i:02d}"
            arrays[f"{key}_t"] = np.asarray(ph.t, float)
            for a in ph.arms:
                arrays[f"{key}_q_{a}"] = np.asarray(ph.q[a], float)
                arrays[f"{key}_qd_{a}"] = np.asarray(ph.qd[a], float)
            entry.update(
                duration=ph.duration,
                samples=len(ph.t),
                arrays={"t": f"{key}_t", **{a: [f"{key}_q_{a}", f"{key}_qd_{a}"] for a in ph.arms}},
                q_first={a: _arr(ph.q[a][0]) for a in ph.arms},
                q_last={a: _arr(ph.q[a][-1]) for a in ph.arms},
            )
        else:
            if ph.stage not in STAGES:
                raise PlanError(f"{path}: gripper phase {i} '{ph.name}' has stage {ph.stage!r}")
            entry.update(width=ph.width, force=ph.force, stage=ph.stage)
            if ph.T_grasp_object is not None:
                entry["T_grasp_object"] = _arr(ph.T_grasp_object)
        phases.append(entry)
    doc = {
        "format": "bicompodiff-plan",
        "version": plan.version,
        "task": plan.task,
        "task_hash": plan.task_hash,
        "task_path": plan.task_path,
        "seed": plan.seed,
        "settings": plan.settings,
        "roles": plan.roles,
        "sample_dt": SAMPLE_DT,
        "duration": plan.duration,
        "key_poses": {k: _arr(v) for k, v in plan.key_poses.items()},
        "key_configs": {k: {a: _arr(q) for a, q in v.items()} for k, v in plan.key_configs.items()},
        "q_start": {a: _arr(q) for a, q in plan.q_start.items()},
        "config_sources": plan.config_sources,
        "fallbacks": plan.fallbacks,
        "intermediate": [_arr(T) for T in plan.intermediate],
        "scores": plan.scores,
        "metrics": plan.metrics,
        "arrays_file": npz_path.name,
        "phases": phases,
    }
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write(npz_path, buf.getvalue())
    atomic_write(path, (json.dumps(doc, indent=1) + "\n").encode())
    return path


def read_plan(path: str | Path) -> Plan:
    """Read and validate a plan. Raises PlanError (one line) on any problem."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise PlanError(f"{path}: file not found") from None
    except json.JSONDecodeError as e:
        raise PlanError(f"{path}: not valid JSON ({e})") from None
    if doc.get("format") != "bicompodiff-plan":
        raise PlanError(f"{path}: not a bicompodiff plan file")
    if doc.get("version") != PLAN_VERSION:
        raise PlanError(f"{path}: plan version {doc.get('version')}, expected {PLAN_VERSION}")
    npz_path = path.with_name(doc.get("arrays_file", path.with_suffix(".npz").name))
    try:
        arrays = dict(np.load(npz_path))
    except (FileNotFoundError, OSError, ValueError) as e:
        raise PlanError(f"{path}: cannot read trajectory file {npz_path.name} ({e})") from None
    phases = []
    for i, e in enumerate(doc["phases"]):
        ph = Phase(name=e["name"], kind=e["kind"], arms=tuple(e["arms"]), t0=float(e["t0"]))
        if ph.kind not in KINDS:
            raise PlanError(f"{path}: phase {i} has unknown kind '{ph.kind}'")
        if ph.is_motion:
            try:
                ph.t = arrays[e["arrays"]["t"]]
                for a in ph.arms:
                    kq, kqd = e["arrays"][a]
                    ph.q[a], ph.qd[a] = arrays[kq], arrays[kqd]
            except KeyError as k:
                raise PlanError(f"{path}: phase {i} '{ph.name}' misses array {k}") from None
            for a in ph.arms:
                if ph.q[a].shape != (len(ph.t), 6) or not np.all(np.isfinite(ph.q[a])):
                    raise PlanError(f"{path}: phase {i} '{ph.name}' has a bad {a} trajectory")
        else:
            ph.width, ph.force, ph.stage = e.get("width"), e.get("force"), e.get("stage")
            if ph.stage not in STAGES:
                raise PlanError(f"{path}: gripper phase {i} '{ph.name}' has stage {ph.stage!r}")
            if e.get("T_grasp_object") is not None:
                T = np.asarray(e["T_grasp_object"], float)
                if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                    raise PlanError(f"{path}: grip phase {i} '{ph.name}' has a bad T_grasp_object")
                ph.T_grasp_object = T
        phases.append(ph)
    return Plan(
        task=doc["task"],
        task_hash=doc["task_hash"],
        task_path=doc.get("task_path", ""),
        seed=int(doc["seed"]),
        settings=doc["settings"],
        key_poses={k: np.array(v) for k, v in doc["key_poses"].items()},
        key_configs={
            k: {a: np.array(q) for a, q in v.items()} for k, v in doc["key_configs"].items()
        },
        q_start={a: np.array(q) for a, q in doc["q_start"].items()},
        phases=phases,
        scores=doc.get("scores", {}),
        metrics=doc.get("metrics", {}),
        roles=doc.get("roles", {"holding": "left", "receiving": "right"}),
        config_sources=doc.get("config_sources", {}),
        fallbacks=doc.get("fallbacks", []),
        intermediate=[np.array(T, float).reshape(4, 4) for T in doc.get("intermediate", [])],
        version=doc["version"],
        source=path,
    )
