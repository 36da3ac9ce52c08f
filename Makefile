# benchd: `make run` starts the bench on the simulated IMU, `make test` runs every test.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: setup sysdeps run demo test lint bench clean lock

setup: $(STAMP)

# The project and its test extras into .venv, pinned by requirements.lock; uPlot for the page.
$(STAMP): pyproject.toml requirements.lock web/package-lock.json
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c requirements.lock -e '.[test]'
	@command -v npm >/dev/null 2>&1 || scripts/install-system-deps
	cd web && npm ci --no-audit --no-fund --loglevel=error
	touch $(STAMP)

# Debian packages the tests need (chromium, PostgreSQL server, npm), only when missing.
sysdeps:
	scripts/install-system-deps

run: setup
	$(BIN)/benchd serve

# Offline: simulate a standard campaign, solve it, print the table.
demo: setup
	$(BIN)/benchd run-demo

# Two workers (pytest-xdist), a file's tests on one worker (module fixtures: daemons, browser).
test: setup sysdeps
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

lint: setup
	$(BIN)/ruff check .

bench: setup
	$(BIN)/python bench/solver_bench.py
	$(BIN)/python bench/driver_bench.py
	$(BIN)/python bench/daemon_bench.py

# Re-resolve the lock from pyproject (needs the registry).
lock:
	rm -rf /tmp/benchd-lock && $(PY) -m venv /tmp/benchd-lock
	/tmp/benchd-lock/bin/pip install --quiet '.[test]'
	/tmp/benchd-lock/bin/pip freeze --exclude benchd > requirements.lock

clean:
	rm -rf $(VENV) .pytest_cache web/node_modules
