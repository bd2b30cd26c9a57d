# Every target creates .venv from nothing when it is missing.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PROFILE ?= paper
WORKERS ?= 2
# pytest-xdist workers for make test (one per core on the 2-core machine)
TEST_WORKERS ?= 2

BENCH_VENV := .venv-bench

.PHONY: setup test lint bench bench-env reproduce clean

$(BIN)/rampbench: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch first, pinned exactly: the CPU build on local disk (a loose range pulls CUDA).
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(BIN)/rampbench

setup: $(BIN)/rampbench

test: setup
	MPLBACKEND=Agg $(BIN)/python -m pytest -q -n $(TEST_WORKERS) tests

lint: setup
	$(BIN)/ruff check rampbench baselines tests benchmarks
	$(BIN)/ruff format --check rampbench baselines tests benchmarks
	$(BIN)/mypy

# TorchRL's C++ extension does not load against the pinned torch 2.13.0, so the replay
# benchmark's TorchRL row needs a bench-only environment with the torch TorchRL was built
# for (a CUDA build from PyPI, several GB; never a runtime dependency).
$(BENCH_VENV)/bin/python:
	$(PYTHON) -m venv $(BENCH_VENV)
	$(BENCH_VENV)/bin/pip install --quiet torchrl==0.14.1 tensordict==0.14.3
	# rampbench's own dependencies from pyproject.toml, all but its torch pin
	$(BENCH_VENV)/bin/pip install --quiet $$($(BENCH_VENV)/bin/python -c "import tomllib; \
		deps = tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']; \
		print(' '.join(d for d in deps if not d.startswith('torch')))")
	$(BENCH_VENV)/bin/pip install --quiet --no-deps -e .

bench-env: $(BENCH_VENV)/bin/python

# The replay benchmark runs in .venv-bench when it exists (with TorchRL), else in .venv.
REPLAY_PYTHON = $(if $(wildcard $(BENCH_VENV)/bin/python),$(BENCH_VENV)/bin/python,$(BIN)/python)

# Measures every benchmark side by side in one run into results/bench.md.new, then puts
# those sections into results/bench.md (stamped with commit, date and machine): its notes
# and any section this run did not measure stay.
bench: setup
	@rm -f results/bench.md.new
	@touch results/bench.md.new
	nice -n 10 $(BIN)/python benchmarks/scenario_speed.py --out results/bench.md.new
	nice -n 10 $(BIN)/python benchmarks/step_phases.py --out results/bench.md.new
	nice -n 10 $(BIN)/python benchmarks/training_speed.py --out results/bench.md.new
	nice -n 10 $(BIN)/python benchmarks/learning_floor.py --out results/bench.md.new
	nice -n 10 $(REPLAY_PYTHON) benchmarks/replay_speed.py --out results/bench.md.new
	nice -n 10 $(BIN)/python benchmarks/scaling.py --out results/bench.md.new
	nice -n 10 $(BIN)/python benchmarks/grid_workers.py --out results/bench.md.new
	nice -n 10 $(BIN)/python benchmarks/core_equivalence.py --out results/bench.md.new
	nice -n 10 $(BIN)/python benchmarks/compile_time.py --out results/bench.md.new
	# the estimates time the committed runs of each root that exists (superseded roots left
	# results/ with planner 1; see results/README.md); TIMED_AT=COMMIT[,COMMIT] prices the
	# paper grid from the runs made at those commits alone (one session's, on one machine)
	$(if $(wildcard results/paper/runs),$(BIN)/python benchmarks/estimate_reproduce.py --profile paper $(wildcard results/quick results/paper) --bare-episodes 6 $(if $(TIMED_AT),--timed-at $(TIMED_AT)) --out results/bench.md.new)
	$(if $(wildcard results/quick/runs),$(BIN)/python benchmarks/estimate_reproduce.py --profile quick results/quick --bare-episodes 6 --out results/bench.md.new)
	$(BIN)/python benchmarks/replace_section.py results/bench.md results/bench.md.new
	rm results/bench.md.new

# The whole job grid of the profile, then the report. Resumable: complete run folders
# are skipped, unfinished ones continued. PROFILE=quick for the short one.
reproduce: setup
	nice -n 10 $(BIN)/rampbench reproduce --profile $(PROFILE) --workers $(WORKERS)
	$(if $(filter paper,$(PROFILE)),$(BIN)/rampbench report --root results/paper --readme README.md --videos)

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache
