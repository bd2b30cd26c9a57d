# Every target creates .venv from nothing when it is missing.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PROFILE ?= paper
WORKERS ?= 2
EPISODES ?= 200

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

# Resumable: finished evaluations are skipped. PROFILE selects the training budget once
# learned methods exist; the reference grid does not train.
reproduce: setup
	@start=$$(date +%s); \
	BIN=$(BIN) benchmarks/reference_grid.sh $(EPISODES) $(WORKERS) && \
	$(BIN)/rampbench report --runs results/reference --out results && \
	echo "make reproduce: $$(( $$(date +%s) - start )) s wall time"

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache
