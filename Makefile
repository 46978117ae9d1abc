# boxfish: two commands on a fresh machine.
#   make run   set up (if needed) and start the operator console on the simulator
#   make test  set up (if needed), then ruff, pyright and the whole pytest suite
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
CHROMIUM := /usr/bin/chromium
# the compiled build of the hot modules (boxfish_native.py): rebuilt when a source changes;
# the build itself skips the compiler when its stamp still matches the compiled modules
NATIVE := build/native/stamp.json
NATIVE_SRC := $(wildcard core/*.py hw/*.py hw/sim/*.py) boxfish_native.py tools/build_native.py

.PHONY: run test setup native lint typecheck pytest bench clean chromium deviations

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[test,native]'
	touch $(STAMP)

# A failed compile is not fatal: everything runs as pure Python, about 1.4x slower
# (make test then fails tests/test_boxfish_native.py, which requires the build).
$(NATIVE): $(NATIVE_SRC) | $(STAMP)
	@$(BIN)/python tools/build_native.py || \
	  echo "boxfish: WARNING: no compiled build; running as pure Python (slower)"

native: $(NATIVE)

setup: $(STAMP) $(NATIVE)

# Debian's chromium for the browser tests (never `playwright install`: no downloads here).
chromium:
	@if [ ! -x $(CHROMIUM) ]; then \
	  echo "installing Debian chromium for the browser tests"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq chromium >/dev/null; \
	fi

run: setup
	$(BIN)/boxfish console $(ARGS)

lint: setup
	$(BIN)/ruff check core hw console trials tests tools examples boxfish_native.py

typecheck: setup
	$(BIN)/pyright

# The whole suite on the compiled build (required: tests/test_boxfish_native.py fails
# without it), then the unit tests of core, hw and trials again on the pure sources
# (skipped when PYTEST_ARGS picks the tests).
pytest: setup chromium
	BOXFISH_REQUIRE_NATIVE=1 $(BIN)/python -m pytest -n 2 -q $(PYTEST_ARGS)
	@if [ -z "$(PYTEST_ARGS)" ]; then \
	  echo "the unit tests again on the pure sources (BOXFISH_PURE=1)"; \
	  BOXFISH_PURE=1 $(BIN)/python -m pytest -n 2 -q tests/core tests/hw tests/trials; \
	fi

test: lint typecheck pytest

bench: setup
	$(BIN)/boxfish bench --json

# docs/deviations.md from the schema and the records it names (RECORD=experiments/
# <date>-ablation.json, PRUNING=experiments/<date>-pruning.json to switch to new ones)
deviations: setup
	$(BIN)/python tools/deviations.py $(if $(RECORD),--record $(RECORD)) $(if $(PRUNING),--pruning $(PRUNING))

clean:
	rm -rf $(VENV) build .pytest_cache .ruff_cache
