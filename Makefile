# Set-up and the two jobs of the README. Each target creates the virtual environment
# on first use: torch 2.13.0 (CPU build) first, so that nothing pulls a CUDA build,
# then this package with its development extras.

VENV ?= .venv
PYTHON ?= python3
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
export MUJOCO_GL ?= egl

.PHONY: install test bench bench-quick env-speed nmpc-timing lint format clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

## The test suite: lint, format check, then pytest (slow tests excluded).
test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) -m pytest -n 2 --dist loadfile

## The main job: the reaching benchmark on its defaults (results in results/reaching).
bench: $(STAMP)
	$(PY) -m benchmarks.reaching --out results/reaching

bench-quick: $(STAMP)
	$(PY) -m benchmarks.reaching --quick --out results/reaching-quick

env-speed: $(STAMP)
	$(PY) -m benchmarks.env_speed --out results

nmpc-timing: $(STAMP)
	$(PY) -m benchmarks.nmpc_timing --out results

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

clean:
	rm -rf $(VENV) results .pytest_cache .ruff_cache
