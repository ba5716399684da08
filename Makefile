# bicompodiff — every target installs .venv on first use.
SHELL := /bin/bash
PY_SYS ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
TASK ?= cup
FAST ?= 0
export MUJOCO_GL ?= egl
export PYTHONDONTWRITEBYTECODE := 1

.DEFAULT_GOAL := help
.PHONY: help install test lint format build sim review snapshots twin-bench train-ik ik-bench \
        train-grasp grasp-bench select-bench motion-bench exec-bench bridge-bench bench-table bench benchmarks calibration-bench clean

help: ## show this help
	@grep -hE '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-14s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PY_SYS) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

install: $(STAMP) ## create .venv and install (done automatically by every target)

lint: $(STAMP) ## ruff check + format check
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP) ## apply ruff format and safe fixes
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .

test: lint ## lint + the whole test suite (what CI runs)
	$(PY) -m pytest -q

build: $(STAMP) ## the wheel and the sdist -> dist/ (the wheel ships mjcf/ and the checkpoints)
	rm -rf build dist
	$(PY) -m build --no-isolation --outdir dist .

sim: $(STAMP) ## plan and execute TASK (cup, t_brick, bridge_brick or a path); FAST=1 for lockstep; STRATEGY=handover|direct|placement forces one (default auto); PROFILE=fast for the fast motion profile; PERCEPTION=cameras plans from the depth cameras
	$(PY) -m executor sim $(TASK) $(if $(filter 1,$(FAST)),--lockstep,) $(if $(STRATEGY),--strategy $(STRATEGY),) $(if $(PROFILE),--profile $(PROFILE),) $(if $(PERCEPTION),--perception $(PERCEPTION),) $(SIM_ARGS)

REVIEW_BIND ?= 127.0.0.1
review: $(STAMP) ## open the latest run's recording (viewer servers on 127.0.0.1; REVIEW_BIND=0.0.0.0 serves the network)
	@run=$$(ls -1dt runs/*/ 2>/dev/null | head -1); test -n "$$run" || { echo "no runs/ yet: make sim first"; exit 2; }; \
	if [ -n "$$DISPLAY$$WAYLAND_DISPLAY" ]; then $(VENV)/bin/rerun --bind $(REVIEW_BIND) $$run/recording.rrd; \
	else echo "no display: serving $$run/recording.rrd to a browser (http://$(REVIEW_BIND):9090)"; \
	$(VENV)/bin/rerun --bind $(REVIEW_BIND) --web-viewer $$run/recording.rrd; fi

.PHONY: soak
SOAK_S ?= 600
soak: $(STAMP) ## soak: SOAK_S s of repeated lockstep and realtime plans -> results/soak.*
	$(PY) -m benchmarks.soak --duration $(SOAK_S) --out results/soak

snapshots: $(STAMP) ## render docs/snapshots/<task>.png for the built-in tasks
	for t in cup t_brick bridge_brick; do $(PY) -m twin snapshot $$t -o docs/snapshots/$$t.png; done

twin-bench: $(STAMP) ## real-time factor of the twin -> results/twin_bench.*
	$(PY) -m benchmarks.twin_rtf --out results/twin_bench

train-ik: $(STAMP) ## generate IK data and train SubnetIK (<= 30 min)
	$(PY) -m planner.kinematics.train

ik-bench: $(STAMP) ## IK benchmark -> results/ik_bench.*
	$(PY) -m benchmarks.ik

train-grasp: $(STAMP) ## generate grasp data and train the grasp prior (<= 60 min)
	$(PY) -m planner.grasp.train

grasp-bench: $(STAMP) ## grasp prior benchmark -> results/grasp_bench.*
	$(PY) -m benchmarks.grasp

select-bench: $(STAMP) ## selection modes vs ReorientBot -> results/select_bench.*
	$(PY) -m benchmarks.selection

motion-bench: $(STAMP) ## motion on selection-approved tuples: success, Traj/bound, Dur/optimal, jerk, time -> results/motion_bench.*
	$(PY) -m benchmarks.motion

exec-bench: $(STAMP) ## streaming jitter and latency over Zenoh -> results/exec_bench.*
	$(PY) -m benchmarks.exec

bridge-bench: $(STAMP) ## the UR bridge's 500 Hz loop under the executor, on the ur_rtde fake, idle and with a CPU hog -> results/bridge_bench.*
	$(PY) -m benchmarks.bridge

bench-table: $(STAMP) ## the paper's configurations end to end on the 3 built-in tasks -> results/bench_builtin.*
	$(PY) -m benchmarks.paper

QUICK ?= 0
bench: $(STAMP) ## every configuration over the 60-task suite, resumable (QUICK=1: 12 tasks; RAY_ADDRESS for a cluster) -> results/bench.*
	$(PY) -m benchmarks.suite $(if $(filter 1,$(QUICK)),--quick --out results/bench_quick,) $(BENCH_ARGS)

N ?= 200
SEED ?= 0
# a set drawn by other code gets another folder, so the journal never mixes two sets' runs
RANDOM_HASH = $(shell MUJOCO_GL=egl $(PY) -c 'from twin.suite.randomset import generator_hash as h; print(h())')
RANDOM_DIR = runs/random_tasks/seed$(SEED)-$(RANDOM_HASH)
# the project's configuration (benchmarks.paper.PRESETS: what make sim runs)
RANDOM_CONFIGS ?= sim
.PHONY: bench-random
bench-random: $(STAMP) ## RANDOM_CONFIGS over N=200 random tasks of SEED=0 (runs/random_tasks), resumable, rows per family and tier -> results/bench_random.*
	$(PY) -m twin.suite random --seed $(SEED) --n $(N) --out $(RANDOM_DIR) --reuse
	$(PY) -m benchmarks.suite --suite $(RANDOM_DIR) --configs $(RANDOM_CONFIGS) --group-by family --out results/bench_random $(BENCH_ARGS)

calibration-bench: $(STAMP) ## registration and servo identification on the twin -> results/calibration_bench.*
	$(PY) -m benchmarks.calib

.PHONY: perception-bench
perception-bench: $(STAMP) ## the object's initial pose from the two simulated depth cameras, built-in + suite easy/medium (QUICK=1: 4 per tier) -> results/perception_bench.*
	$(PY) -m benchmarks.perception $(if $(filter 1,$(QUICK)),--quick,)

.PHONY: perception-figure
perception-figure: $(STAMP) ## the cameras' depth views and the fused cloud of cup and suite_medium_05 -> docs/perception_cloud.png
	$(PY) -m benchmarks.perception_figure

benchmarks: twin-bench ik-bench grasp-bench select-bench motion-bench exec-bench bridge-bench bench-table bench ## every benchmark above

.PHONY: suite
suite: $(STAMP) ## regenerate the 60-task suite (mjcf/tasks/suite), check it, render docs/suite.png
	$(PY) -m twin.suite generate
	$(PY) -m twin.suite check
	$(PY) -m twin.suite sheet -o docs/suite.png

clean: ## remove caches (keeps .venv)
	rm -rf .pytest_cache .ruff_cache build dist *.egg-info
