# benchd: `make run` starts the bench on the simulated IMU, `make test` runs every test.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: setup run test lint bench clean lock

setup: $(STAMP)

# Installs the project and its test extras into .venv, pinned by requirements.lock.
$(STAMP): pyproject.toml requirements.lock
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c requirements.lock -e '.[test]'
	touch $(STAMP)

run: setup
	$(BIN)/benchd run-demo

test: setup
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

lint: setup
	$(BIN)/ruff check .

bench: setup
	$(BIN)/python bench/solver_bench.py

# Re-resolve the lock from pyproject (needs the registry).
lock:
	rm -rf /tmp/benchd-lock && $(PY) -m venv /tmp/benchd-lock
	/tmp/benchd-lock/bin/pip install --quiet '.[test]'
	/tmp/benchd-lock/bin/pip freeze --exclude benchd > requirements.lock

clean:
	rm -rf $(VENV) .pytest_cache
