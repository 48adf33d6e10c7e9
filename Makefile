# Every target creates .venv if it is missing and installs the package into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export NUMBA_CACHE_DIR := $(CURDIR)/.numba_cache
export OPENBLAS_NUM_THREADS := 1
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
