# The two quick-start commands: `make repro` (whole pipeline on the synthetic SUV) and `make test`.
PY ?= python3
VENV ?= .venv
BIN := $(abspath $(VENV))/bin
export DVC_NO_ANALYTICS := 1

.PHONY: install repro test lint bench

$(BIN)/ddk: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# The CPU build first: a plain torch requirement would pull a multi-GB CUDA build.
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[test,mf4]'
	touch $(BIN)/ddk

install: $(BIN)/ddk

repro: install
	$(BIN)/dvc config core.check_update false
	PATH=$(BIN):$$PATH $(BIN)/dvc repro

test: install
	$(BIN)/pytest -n 2

# ruff (lint and format) and mypy (pyproject's [tool.mypy]: pipeline/ and ddk/ with every def annotated,
# tests/ and benchmarks/ checked without that); CI runs it before the tests.
lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

bench: install
	for b in benchmarks/*.py; do $(BIN)/python $$b || exit 1; done
