"""Calibration of the real cell, so that the twin and the planner match it (docs/calibration.md).

- base-to-base registration: `python -m calibration collect` records paired tool-point
  positions of both arms over Zenoh (calibration.collect; `--auto` drives the twin,
  calibration.autodrive), `python -m calibration solve` fits the relative base transform
  (calibration.register) and writes it into the cell config (calibration.cellfile);
- servo identification: `python -m calibration excite` streams a small excitation and logs
  commanded vs measured joints (calibration.excite), `python -m calibration servo RUN` fits
  each joint's response (calibration.servo_fit) and writes the cell config's `servo:` section;
- camera extrinsics: `python -m calibration camera NAME` measures a depth camera's pose from
  a ball one arm holds, on the twin (calibration.camera), and writes its `cameras:` entry;
- `python -m benchmarks.calib`: both on the twin -> results/calibration_bench.*.
"""
