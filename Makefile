# Two commands: `make run` (install into .venv and start the web app) and `make test`.
# `make test-under-load` runs the same suite beside two CPU burners (installs nothing;
# VENV=... points it at an existing environment).
PY ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: run test test-under-load install install-test system-deps lint bench

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

install: $(BIN)/python
	$(BIN)/pip install -q -e .

install-test: $(BIN)/python
	$(BIN)/pip install -q -e ".[dev]"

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
