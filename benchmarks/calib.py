"""`python -m benchmarks.calib`: calibration accuracy on the twin -> results/calibration_bench.*

Registration: the twin served with the right base displaced by DISPLACEMENT, 27 pairs
collected over Zenoh by `collect --auto`, solved noise-free, with 1 mm RMS noise on every
point of both arms (over --seeds draws: median, 95th percentile, max) and with one pair
touched 25 mm off. Servo: the twin served with KNOWN_SERVO, `excite` + the fit; relative
error of every identified parameter. Wall times on a shared machine are noisy.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from benchmarks import REPO
from twin.servo import JointResponse

#: the right base's true displacement from the nominal config: [m], xyz [deg] about its origin
DISPLACEMENT = ((0.03, -0.02, 0.015), (1.0, -1.5, 2.5))
#: a UR-like servo response (tens of ms dead time, 2-3 Hz second-order lag)
KNOWN_SERVO = {
    "shoulder_pan": JointResponse("second_order", 0.030, 14.0, 0.8),
    "shoulder_lift": JointResponse("second_order", 0.036, 12.0, 0.9),
    "elbow": JointResponse("second_order", 0.028, 16.0, 0.75),
    "wrist_1": JointResponse("second_order", 0.030, 18.0, 0.85),
    "wrist_2": JointResponse("second_order", 0.026, 22.0, 0.9),
    "wrist_3": JointResponse("second_order", 0.026, 20.0, 1.0),
}
NOISE_RMS = 1e-3  #: [m] RMS measurement noise per point and arm
LEASE_MS = 5000  #: [ms] Zenoh lease of the benchmark's (and tests') twin and clients


def displaced(T: np.ndarray, displacement=DISPLACEMENT) -> np.ndarray:
    """T moved by displacement = (dpos [m], xyz angles [deg] about T's origin)."""
    dp, drot = displacement
    D = np.eye(4)
    D[:3, :3] = Rotation.from_euler("xyz", drot, degrees=True).as_matrix()
    out = T @ D
    out[:3, 3] = T[:3, 3] + np.asarray(dp)
    return out


@contextmanager
def served_twin(cell: Path, log: Path, setpoint_timeout: float = 5.0, lease_ms: int = LEASE_MS):
    """`python -m twin serve cup --lockstep` with BICELL_CELL=cell; yields its endpoint.

    setpoint_timeout [s], lease_ms: a loaded 2-core machine can deschedule a process for
    longer than the lockstep twin's default 0.5 s setpoint timeout and 1 s Zenoh lease (the
    clients connect with the same LEASE_MS).
    """
    from executor.procs import free_port, stop_process

    ep = f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "BICELL_CELL": str(cell)}
    cmd = [sys.executable, "-m", "twin", "serve", "cup", "--lockstep", "--listen", ep]
    cmd += ["--setpoint-timeout", str(setpoint_timeout), "--lease-ms", str(lease_ms)]
    cmd += ["--exit-with-parent"]
    with open(log, "w") as f:
        proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=f, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 90
        while "twin serving" not in log.read_text():
            if proc.poll() is not None:
                raise RuntimeError(f"the twin exited: {log.read_text()[-300:]}")
            if time.monotonic() > deadline:
                raise RuntimeError("the twin did not start within 90 s")
            time.sleep(0.05)
        yield ep
    finally:
        stop_process(proc)


def make_cells(d: Path) -> dict[str, Path]:
    """nominal, true (right base displaced) and servo (KNOWN_SERVO) copies of the config."""
    from calibration.cellfile import write_base, write_servo
    from twin.cell import DEFAULT_CELL, load_cell

    out = {k: d / f"{k}.yaml" for k in ("nominal", "true", "servo")}
    for p in out.values():
        shutil.copy(DEFAULT_CELL, p)
    write_base(out["true"], "right", displaced(load_cell(out["true"]).T_world_base("right")), "x")
    write_servo(out["servo"], KNOWN_SERVO, "known values of the benchmark")
    for p in d.glob("*.bak-*"):
        p.unlink()
    return out


def _errors(pairs_doc: dict, cells: dict) -> tuple[float, float, float]:
    """(position error [mm], rotation error [deg], RMS residual [mm]) of solving pairs_doc."""
    from calibration.rigid import rot_deg
    from calibration.solve import solve
    from twin.cell import load_cell

    with tempfile.TemporaryDirectory() as t:
        p = Path(t) / "pairs.json"
        p.write_text(json.dumps(pairs_doc))
        res = solve(p, load_cell(cells["nominal"]), bootstrap=0)
    a, b = res.T_world_other_new, load_cell(cells["true"]).T_world_base("right")
    dpos = float(np.linalg.norm(a[:3, 3] - b[:3, 3]) * 1000)
    return dpos, rot_deg(a[:3, :3] @ b[:3, :3].T), res.reg.rms * 1000


def registration_rows(d: Path, cells: dict, seeds: int) -> tuple[list[dict], dict]:
    from calibration.collect import DEFAULT_TOOL, collect, grid_targets
    from executor.link import RobotLink
    from twin.cell import load_cell

    nominal, true = load_cell(cells["nominal"]), load_cell(cells["true"])
    out = d / "pairs.json"
    tools = {"left": DEFAULT_TOOL, "right": DEFAULT_TOOL}
    with served_twin(cells["true"], d / "twin_reg.log") as ep:
        link = RobotLink(connect=ep, lease_ms=LEASE_MS)
        try:
            t0 = time.monotonic()
            targets = grid_targets(nominal.handover_center, 0.4, 3)
            n = collect(link, nominal, out, tools, list(targets), 27, auto=true, settle_s=0.15)
            wall = time.monotonic() - t0
        finally:
            link.close()
    doc = json.loads(out.read_text())
    rows = []
    e = _errors(doc, cells)
    rows.append(
        {"name": "registration_noise_free", "pos_err_mm": e[0], "rot_err_deg": e[1], "rms_mm": e[2]}
    )
    errs = []
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        nd = json.loads(json.dumps(doc))
        for p in nd["pairs"]:
            for a in ("left", "right"):
                p[a]["p_base"] = list(np.add(p[a]["p_base"], rng.normal(0, NOISE_RMS / 3**0.5, 3)))
        errs.append(_errors(nd, cells))
    E = np.array(errs)
    rows.append(
        {
            "name": "registration_noise_1mm",
            "seeds": seeds,
            "pos_err_p50_mm": float(np.median(E[:, 0])),
            "pos_err_p95_mm": float(np.percentile(E[:, 0], 95)),
            "pos_err_max_mm": float(E[:, 0].max()),
            "rot_err_p50_deg": float(np.median(E[:, 1])),
            "rot_err_p95_deg": float(np.percentile(E[:, 1], 95)),
            "rot_err_max_deg": float(E[:, 1].max()),
            "rms_p50_mm": float(np.median(E[:, 2])),
        }
    )
    od = json.loads(json.dumps(doc))
    od["pairs"][12]["right"]["p_base"] = list(
        np.add(od["pairs"][12]["right"]["p_base"], [0.0, 0.025, 0.0])
    )
    e = _errors(od, cells)
    rows.append(
        {
            "name": "registration_outlier_25mm",
            "pos_err_mm": e[0],
            "rot_err_deg": e[1],
            "rms_mm": e[2],
        }
    )
    return rows, {"pairs": n, "collect_wall_s": wall}


def servo_rows(d: Path, cells: dict) -> tuple[list[dict], dict]:
    from calibration.excite import run_excitation
    from calibration.servo_fit import fit_log, load_log
    from executor.link import RobotLink

    with served_twin(cells["servo"], d / "twin_servo.log") as ep:
        link = RobotLink(connect=ep, lease_ms=LEASE_MS)
        try:
            t0 = time.monotonic()
            run_excitation(link, d / "servo_log.npz", progress=lambda m: None)
            excite_wall = time.monotonic() - t0
        finally:
            link.close()
    t0 = time.monotonic()
    fits = fit_log(load_log(d / "servo_log.npz"))
    fit_wall = time.monotonic() - t0
    rows = []
    for name, known in KNOWN_SERVO.items():
        c = fits[name].chosen
        row = {"name": f"servo_{name}", "model_ok": c.model == known.model}
        for k in ("delay_s", "wn", "zeta"):
            row[f"{k.split('_')[0]}_err_pct"] = 100 * (getattr(c, k) / getattr(known, k) - 1)
        row["heldout_rms_mrad"] = fits[name].heldout_rms[c.model] * 1000
        rows.append(row)
    return rows, {"excite_wall_s": excite_wall, "fit_wall_s": fit_wall}


def markdown(payload: dict) -> str:
    reg = {r["name"]: r for r in payload["rows"] if r["name"].startswith("registration")}
    nf, nz, ol = (
        reg[k]
        for k in ("registration_noise_free", "registration_noise_1mm", "registration_outlier_25mm")
    )
    lines = [
        "# Calibration benchmark",
        "",
        f"`{payload['command']}` on {payload['machine']}, {payload['date']}.",
        "The lockstep twin served over Zenoh (loopback) with the right base displaced by "
        f"{payload['displacement_mm']:.1f} mm / {payload['displacement_deg']:.2f} deg; "
        f"{payload['pairs']} pairs collected by `collect --auto` (27-point grid, 0.4 m cube).",
        "",
        "| registration | base position error | base rotation error | RMS residual |",
        "|---|---|---|---|",
        f"| noise-free | {nf['pos_err_mm']:.4f} mm | {nf['rot_err_deg']:.5f} deg | "
        f"{nf['rms_mm']:.4f} mm |",
        f"| 1 mm RMS noise, {nz['seeds']} draws: median / p95 / max | "
        f"{nz['pos_err_p50_mm']:.2f} / {nz['pos_err_p95_mm']:.2f} / {nz['pos_err_max_mm']:.2f} mm"
        f" | {nz['rot_err_p50_deg']:.3f} / {nz['rot_err_p95_deg']:.3f} / "
        f"{nz['rot_err_max_deg']:.3f} deg | {nz['rms_p50_mm']:.2f} mm |",
        f"| one pair 25 mm off (rejected) | {ol['pos_err_mm']:.4f} mm | {ol['rot_err_deg']:.5f} "
        f"deg | {ol['rms_mm']:.4f} mm |",
        "",
        "Servo identification of the twin served with a known `servo:` section "
        "(relative error of each identified parameter):",
        "",
        "| joint | model right | delay | wn | zeta | held-out RMS |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for r in payload["rows"]:
        if r["name"].startswith("servo_"):
            lines.append(
                f"| {r['name'][6:]} | {'yes' if r['model_ok'] else 'no'} | "
                f"{r['delay_err_pct']:+.1f} % | {r['wn_err_pct']:+.1f} % | "
                f"{r['zeta_err_pct']:+.1f} % | {r['heldout_rms_mrad']:.3f} mrad |"
            )
    lines += [
        "",
        f"Wall times (shared machine, noisy): collect {payload['collect_wall_s']:.1f} s, "
        f"excite {payload['excite_wall_s']:.1f} s, fit {payload['fit_wall_s']:.1f} s.",
        "",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    from calibration.rigid import rot_deg
    from twin.cell import load_cell
    from twin.files import machine, write_results

    ap = argparse.ArgumentParser(prog="python -m benchmarks.calib", description=__doc__)
    ap.add_argument("--out", default=str(REPO / "results" / "calibration_bench"))
    ap.add_argument("--seeds", type=int, default=50, help="noise draws")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as t:
        d = Path(t)
        cells = make_cells(d)
        reg, reg_info = registration_rows(d, cells, args.seeds)
        srv, srv_info = servo_rows(d, cells)
        a = load_cell(cells["nominal"]).T_world_base("right")
        b = load_cell(cells["true"]).T_world_base("right")
    payload = {
        "command": "python -m benchmarks.calib"
        + (f" --seeds {args.seeds}" if args.seeds != 50 else ""),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(f"load avg {os.getloadavg()[0]:.1f}"),
        "displacement_mm": float(np.linalg.norm(b[:3, 3] - a[:3, 3]) * 1000),
        "displacement_deg": rot_deg(b[:3, :3] @ a[:3, :3].T),
        "rows": reg + srv,
        **reg_info,
        **srv_info,
    }
    write_results(args.out, payload, markdown(payload))
    print(markdown(payload))
    return 0


if __name__ == "__main__":
    sys.exit(main())
