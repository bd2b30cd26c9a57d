# Every target creates .venv from nothing when it is missing.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PROFILE ?= paper
WORKERS ?= 2

.PHONY: setup test lint bench reproduce clean

$(BIN)/rampbench: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch first, pinned exactly: the CPU build on local disk (a loose range pulls CUDA).
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(BIN)/rampbench

setup: $(BIN)/rampbench

test: setup
	MPLBACKEND=Agg $(BIN)/python -m pytest -q tests

lint: setup
	$(BIN)/ruff check rampbench baselines tests benchmarks
	$(BIN)/ruff format --check rampbench baselines tests benchmarks
	$(BIN)/mypy

bench: setup
	nice -n 10 $(BIN)/python benchmarks/scenario_speed.py --out results/bench.md
	nice -n 10 $(BIN)/python benchmarks/fast_path_equivalence.py --out results/bench.md

# The whole job grid of the profile, then the report. Resumable: complete run folders
# are skipped, unfinished ones continued. PROFILE=quick for the short one.
reproduce: setup
	nice -n 10 $(BIN)/rampbench reproduce --profile $(PROFILE) --workers $(WORKERS)

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache
