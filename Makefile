# `make run` and `make test` work from nothing: they create .venv, install torch's CPU
# build first (a wheel on this disk; an unpinned torch would pull a multi-GB CUDA build),
# then the project with the extras each command needs.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
BIN    := $(VENV)/bin
TORCH  ?= torch==2.13.0
EXTRAS_RUN  := vlm
EXTRAS_TEST := ros,vlm,local-vlm,bench,cluster,dev
SCENARIO ?= s3_member_leaves
TREE     ?= companion
SEED     ?= 0

.PHONY: run test test-fast install install-run lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip setuptools wheel

$(VENV)/.torch: | $(BIN)/python
	$(BIN)/pip install -q $(TORCH)
	touch $@

$(VENV)/.installed-run: pyproject.toml setup.py $(VENV)/.torch
	$(BIN)/pip install -q -e ".[$(EXTRAS_RUN)]"
	touch $@

$(VENV)/.installed-test: pyproject.toml setup.py $(VENV)/.torch
	$(BIN)/pip install -q -e ".[$(EXTRAS_TEST)]"
	touch $@ $(VENV)/.installed-run

install-run: $(VENV)/.installed-run
install: $(VENV)/.installed-test

run: install-run
	mkdir -p runs
	$(BIN)/bt-companion sim --scenario $(SCENARIO) --tree $(TREE) --seed $(SEED) --perception lidar --record runs/$(SCENARIO)

test: install
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest

# the inner loop: everything but the tests marked slow (make test runs those too)
test-fast: install
	$(BIN)/python -m pytest -m "not slow"

lint: install
	$(BIN)/ruff check .
	$(BIN)/mypy

bench: install
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf build install log runs .pytest_cache .mypy_cache
