# Mocap Path: developer and CI entry points. Works from a clean clone:
#   make test    lint + tests (creates .venv on first use)
#   make build   extension zip in dist/, validated
# Variables can be overridden: make PY=python3.11 VENV=.venv test

PY       ?= python3.11
VENV     ?= .venv
VENV_LTS ?= .venv-lts
# Newest Blender 4.5 LTS wheel on PyPI (checked with `pip index versions bpy`).
BPY_LTS  ?= 4.5.17
DIST     ?= dist
PYTEST_ARGS ?=

PYTHON     := $(VENV)/bin/python
PYTHON_LTS := $(VENV_LTS)/bin/python
STAMP      := $(VENV)/.stamp
STAMP_LTS  := $(VENV_LTS)/.stamp
PIP_FLAGS  := --disable-pip-version-check --no-input -q

# Blender's extension tool ships inside the bpy wheel. Resolved lazily (recursive
# variable) so it is found after `setup` has created the venv.
BLENDER_EXT = $(PYTHON) $(firstword $(wildcard \
	$(VENV)/lib/python3*/site-packages/bpy/[0-9]*/scripts/addons_core/bl_pkg/cli/blender_ext.py))

EXT_ID      := $(shell sed -n 's/^id *= *"\(.*\)"/\1/p' blender_manifest.toml)
EXT_VERSION := $(shell sed -n 's/^version *= *"\(.*\)"/\1/p' blender_manifest.toml)
ZIP         := $(DIST)/$(EXT_ID)-$(EXT_VERSION).zip

.PHONY: setup test lint build validate demo bench bench-quick test-lts clean distclean

setup: $(STAMP)

$(STAMP): requirements-dev.txt
	@test -x $(PYTHON) || $(PY) -m venv $(VENV)
	$(PYTHON) -m pip install $(PIP_FLAGS) -r requirements-dev.txt
	@touch $@

lint: setup
	$(VENV)/bin/ruff check .

test: lint
	$(PYTHON) -m pytest $(PYTEST_ARGS)

validate: setup
	$(BLENDER_EXT) validate .

build: setup
	@mkdir -p $(DIST)
	rm -f $(ZIP)
	$(BLENDER_EXT) build --source-dir . --output-dir $(DIST)
	$(BLENDER_EXT) validate $(ZIP)

demo: setup
	$(PYTHON) batch.py demo

bench: setup
	$(PYTHON) bench/run.py

bench-quick: setup
	$(PYTHON) bench/run.py --quick

# Second venv with the Blender 4.5 LTS module, to see how the add-on fares there.
$(STAMP_LTS): requirements-dev.txt Makefile
	@test -x $(PYTHON_LTS) || $(PY) -m venv $(VENV_LTS)
	$(PYTHON_LTS) -m pip install $(PIP_FLAGS) bpy==$(BPY_LTS) \
		$$(grep -E '^(pytest|numpy|hypothesis)==' requirements-dev.txt)
	@touch $@

test-lts: $(STAMP_LTS)
	$(PYTHON_LTS) -m pytest $(PYTEST_ARGS)

clean:
	rm -rf $(DIST) out .pytest_cache .ruff_cache
	find . -path ./$(VENV) -prune -o -path ./$(VENV_LTS) -prune -o \
		-name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV) $(VENV_LTS)
