# One-command set-up on a fresh machine: `make demo` (the main job) and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
LOCK := requirements/lock.txt
EXTRAS := dev,ray,rl,depth
LATEST := .venv-latest
# The newest builds pyproject allows that lie on this project's machines (pip takes them from
# local disk there); named here so that the drift check does not pull a CUDA build from PyPI.
TORCH := torch==2.14.1 torchvision==0.29.1
export MUJOCO_GL ?= egl

.PHONY: install test lint format demo demo-full test-latest lock clean

# The venv holds exactly the lock: rebuilt from nothing whenever the lock or pyproject changes.
$(STAMP): $(LOCK) pyproject.toml
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet $$(grep -E '^pip==' $(LOCK))
	$(BIN)/python -m pip install --quiet -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps -e .
	$(BIN)/python -m pip check
	touch $(STAMP)

install: $(STAMP)

# Import-linter and mypy find modules on disk, so they read a link tree of the installed layout
# (masslift.envs is envs/ there); pyproject's mypy_path names the same folder.
LAYOUT := build/layout

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python .ci/layout_tree.py $(LAYOUT)
	cd $(LAYOUT) && $(abspath $(BIN))/lint-imports --no-logo $(CURDIR)/pyproject.toml
	$(BIN)/mypy

format: install
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

test: lint
	$(BIN)/pytest

demo: install
	$(BIN)/masslift demo --out results/demo

demo-full: install
	$(BIN)/masslift demo --full --out results/demo-full

# Drift check (not run by CI): the newest releases pyproject's ranges allow, in a throwaway venv.
test-latest:
	rm -rf $(LATEST)
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install --quiet --upgrade pip
	$(LATEST)/bin/python -m pip install --quiet $(TORCH)
	$(LATEST)/bin/python -m pip install --quiet --upgrade --upgrade-strategy eager -e ".[$(EXTRAS)]"
	$(LATEST)/bin/python -m pip list --format freeze | grep -iE '^(mujoco|gymnasium|numpy|torch|ray|stable)'
	$(LATEST)/bin/ruff check .
	$(LATEST)/bin/pytest

# An upgrade is a decision: lock what `make test-latest` just passed with, then commit the lock.
lock: test-latest
	{ echo "# Exact versions the tests passed with (Python 3.11, Linux x86_64). Made by make lock."; \
	  $(LATEST)/bin/python -m pip freeze --all --exclude-editable; } > $(LOCK).tmp
	mv $(LOCK).tmp $(LOCK)

clean:
	rm -rf $(VENV) $(LATEST) results build .pytest_cache .ruff_cache .mypy_cache
