# Two commands: `make run` (install into .venv and start the web app) and `make test`.
# `make test-under-load` runs the same suite beside two CPU burners (installs nothing;
# VENV=... points it at an existing environment).
PY ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: run test test-under-load install install-test system-deps lint bench lock

LOCK := requirements.lock

$(BIN)/python:
	$(PY) -m venv $(VENV)

# Everything from the lock (exact versions, hashes checked, nothing resolved), then the
# project itself without dependencies. The stamp re-runs it when the lock changes.
$(VENV)/.installed: $(LOCK) pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q --require-hashes --no-deps -r $(LOCK)
	$(BIN)/python -m pip install -q --no-deps --no-build-isolation -e .
	$(BIN)/python -m pip check
	touch $@

install: $(VENV)/.installed

# The tests also run MuJoCo Warp on the CPU (the optional [gpu] extra, its own lock).
GPU_LOCK := requirements-gpu.lock
$(VENV)/.installed-gpu: $(GPU_LOCK) $(VENV)/.installed
	$(BIN)/python -m pip install -q --require-hashes --no-deps -r $(GPU_LOCK)
	$(BIN)/python -m pip check
	touch $@

install-test: $(VENV)/.installed-gpu

# Regenerate the lock after changing dependencies in pyproject.toml (a deliberate change:
# commit the new lock with it). pip's own configuration on this machine supplies the CPU
# build of torch (/opt/wheels), so its hash is the one recorded.
lock: $(BIN)/python
	$(BIN)/python -m pip install -q pip-tools
	$(BIN)/pip-compile -q --generate-hashes --allow-unsafe --extra dev --strip-extras \
	  -o $(LOCK) pyproject.toml
	$(BIN)/pip-compile -q --generate-hashes --allow-unsafe --strip-extras \
	  -o $(GPU_LOCK) requirements-gpu.in

run: install
	$(BIN)/python -m app

# Debian packages the tests use: chromium for the browser test, ROS 1 for the bridge test.
system-deps:
	@command -v chromium >/dev/null 2>&1 && command -v roscore >/dev/null 2>&1 || \
	  (apt-get install -y -q chromium ros-core python3-rospy python3-rosbag \
	     python3-geometry-msgs python3-nav-msgs >/dev/null 2>&1 || \
	   (apt-get update -q >/dev/null && apt-get install -y -q chromium ros-core python3-rospy \
	     python3-rosbag python3-geometry-msgs python3-nav-msgs >/dev/null)) || \
	  echo "warning: could not install chromium/ROS; their tests will fail"

test: install-test system-deps
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

# The whole suite (ruff + pytest, as `make test`, without the install) while two
# CPU-burning processes run beside it; exits with the suite's status.
test-under-load:
	VENV=$(VENV) tests/under_load.sh

lint: install-test
	$(BIN)/ruff check .

bench: install
	$(BIN)/python -m app bench --json
