# Every target creates .venv if it is missing and installs the package into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export NUMBA_CACHE_DIR := $(CURDIR)/.numba_cache
export OPENBLAS_NUM_THREADS := 1
# OpenBLAS picks its kernels by CPU, and their round-off differs: hot_blob N = 625 (best,
# lattice) moves by 1.5e-6 in T at t = 0.005 between the Haswell and SkylakeX kernels of
# one machine, and runs that are sensitive to it (the lattice, blow-ups, long convection)
# change in their printed digits. The committed reports were made with the Haswell
# kernels: with them the stability study's 28 runs on an AVX-512 machine give its table
# to the printed digit (all but the run-file names, whose keys carry the code hash); with
# that machine's own SkylakeX kernels 19 cells in 8 of its 28 rows differ (2026-12-18).
# So every target pins them; OPENBLAS_CORETYPE=... make ... overrides (a CPU without AVX2
# needs an older core, e.g. Sandybridge, and gets numbers of its own).
export OPENBLAS_CORETYPE ?= Haswell
export OMP_NUM_THREADS := 1
export MPLBACKEND := Agg

COMPARE_FLAGS := $(if $(QUICK),--quick,) $(if $(FULL),--full,)

.PHONY: test test-slow compare bench clean lint venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check mps reference comparisons tests
	$(BIN)/ruff format --check mps reference comparisons tests

test: $(STAMP) lint
	$(BIN)/python -m pytest -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

compare: $(STAMP)
	$(BIN)/mpsbench compare $(COMPARE_FLAGS)

bench: $(STAMP)
	$(BIN)/mpsbench bench

clean:
	rm -rf $(VENV) .numba_cache .pytest_cache build *.egg-info runs
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
