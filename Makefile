SHELL := bash
.SHELLFLAGS := -eu -o pipefail -c
MAKEFLAGS += --warn-undefined-variables --no-builtin-rules
.DELETE_ON_ERROR:
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
MECH ?= fourbar
SWEEP ?= fourbar_crank_tolerance
ARGS ?=

.PHONY: help venv slicer list optimize build check report sweep test bench clean

help: ## list the targets
	@grep -E '^[a-z]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-10s %s\n", $$1, $$2}'

$(VENV)/.stamp: pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
	  || { echo "error: $(PYTHON) is older than Python 3.11 (set PYTHON=python3.11 or newer)" >&2; exit 1; }
	@echo "setting up $(VENV): installing build123d/OCCT, manifold3d, trimesh, numpy, scipy, matplotlib from PyPI (about 100 s, once)"
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install --progress-bar on -e '.[test]'
	touch $@
	@echo "$(VENV) ready: make targets use it; or run .venv/bin/pipeline, or 'source .venv/bin/activate' first"

venv: $(VENV)/.stamp ## create .venv and install the project with its test extras

list: venv ## list the models in models/ (MECH=NAME for the other targets)
	$(PY) -m pipeline list $(ARGS)

SLICER_PKG := prusa-slicer

slicer: ## install PrusaSlicer (Debian prusa-slicer) for the slice step and its tests
	@if command -v prusa-slicer >/dev/null; then exit 0; fi; \
	if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $(SLICER_PKG); \
	else \
		echo "make slicer: prusa-slicer is not installed and this is not root with apt-get: install the Debian package $(SLICER_PKG)" >&2; \
		exit 1; \
	fi

optimize: venv ## certified optimal build pose of models/$(MECH).yaml
	$(PY) -m pipeline optimize models/$(MECH).yaml $(ARGS)

build: venv ## optimize, build CAD, export, check and report models/$(MECH).yaml into out/$(MECH)/
	$(PY) -m pipeline build models/$(MECH).yaml $(ARGS)

check: venv ## re-run the clearance checks on out/$(MECH)/
	$(PY) -m pipeline check out/$(MECH) $(ARGS)

report: venv ## re-write the report of out/$(MECH)/
	$(PY) -m pipeline report out/$(MECH) $(ARGS)

sweep: venv ## every variant of models/sweeps/$(SWEEP).yaml into out/sweeps/<name>/ (results, sweep.html)
	$(PY) -m pipeline sweep models/sweeps/$(SWEEP).yaml $(ARGS)

test: venv slicer ## run the test suite on every core (installs the slicer first, see slicer)
	$(PY) -m pytest tests -q -n auto --dist loadgroup

bench: venv ## benchmarks (ratios against baselines from the same run)
	$(PY) -m pipeline.bench $(ARGS)

clean: ## remove generated output
	rm -rf out/*/ .pytest_cache
