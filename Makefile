# The two quick-start commands: `make repro` (whole pipeline on the synthetic SUV) and `make test`.
PY ?= python3
VENV ?= .venv
BIN := $(abspath $(VENV))/bin
export DVC_NO_ANALYTICS := 1
SHELL := /bin/bash

.PHONY: install repro test lint bench

# uv installs what pip installed, in one resolve and in parallel: 33 s where pip took 183 s (docs/2026-12-23-repro.md).
# It reads no pip configuration, so the folders pip finds wheels in (PIP_FIND_LINKS or pip's global.find-links:
# this machine's CPU torch) are passed on; elsewhere set FIND_LINKS, or UV_EXTRA_INDEX_URL to a CPU torch index.
FIND_LINKS ?= $(or $(PIP_FIND_LINKS),$(shell $(PY) -m pip config get global.find-links 2>/dev/null))

$(BIN)/ddk: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q uv
	# The CPU build, pinned by its local label: a plain torch requirement would pull a multi-GB CUDA build.
	$(BIN)/uv pip install -q --python $(BIN)/python $(foreach f,$(FIND_LINKS),--find-links $(f)) torch==2.13.0+cpu -e '.[test,mf4]'
	touch $(BIN)/ddk

install: $(BIN)/ddk

# The five trainings are three quarters of the run. One torch thread each (train.threads: 1), two at a time fill the
# two cores: 1.4x the throughput of one two-thread training after another (docs/2026-12-24-lanes.md). dvc releases its
# repo lock while a stage's command runs, so two `dvc repro` of disjoint stages run side by side, each waiting its turn
# to record (--wait-for-lock), each stage alone (--single-item: the upstream is `dvc repro episodes`, run first, and a
# skipped upstream stage would take its outputs' write lock); each lane's lines are prefixed. A plain `dvc repro` then
# runs the rest. LANES= runs all in one `dvc repro`; a project whose models.koopman differs names its own lanes.
LANES ?= train@ddk,train@deepedmd train@ddk_paper,train@wddk,train@lran
DVC = PATH=$(BIN):$$PATH $(BIN)/dvc

repro: install
	$(BIN)/dvc config core.check_update false
ifneq ($(strip $(LANES)),)
	$(DVC) repro episodes
	pids=""; for lane in $(LANES); do \
	  ( set -o pipefail; $(DVC) --wait-for-lock repro --single-item $$(echo $$lane | tr , ' ') 2>&1 | sed -u "s/^/[$$lane] /" ) & pids="$$pids $$!"; \
	done; rc=0; for p in $$pids; do wait $$p || rc=1; done; exit $$rc
endif
	$(DVC) repro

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
