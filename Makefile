# boxfish: two commands on a fresh machine.
#   make run   set up (if needed) and start the operator console on the simulator
#   make test  set up (if needed), then ruff, pyright and the whole pytest suite
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
CHROMIUM := /usr/bin/chromium

.PHONY: run test setup lint typecheck pytest bench clean chromium

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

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
	$(BIN)/ruff check core hw console tests

typecheck: setup
	$(BIN)/pyright

pytest: setup chromium
	$(BIN)/python -m pytest -n 2 -q $(PYTEST_ARGS)

test: lint typecheck pytest

bench: setup
	$(BIN)/boxfish bench --json

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
