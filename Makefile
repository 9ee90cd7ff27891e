# The two commands a fresh machine needs:  `make demo`  and  `make test`.
# Both set up what they need first, idempotently: system libraries, the venv, the locked packages.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.footprobe-installed
# uv, pinned, in .uv/ of its own: it installs exactly uv.lock into .venv (`make lock` moves the lock).
UV_VERSION := 0.13.15
UV := .uv/bin/uv
UV_STAMP := .uv/uv-$(UV_VERSION).installed
export UV_PYTHON := $(PYTHON)
export UV_PYTHON_DOWNLOADS := never
# the platform's certificate store too, as pip does: labs behind a TLS-inspecting proxy add their CA there
export UV_SYSTEM_CERTS ?= 1
# no bytecode at install: compiling all 12,600 files of the locked packages took 15 s of a fresh clone's setup, while
# the few thousand modules a session imports compile on first import in 4 s (and are cached in __pycache__ then)
export UV_COMPILE_BYTECODE := 0
export MUJOCO_GL ?= egl
export RERUN_ANALYTICS := false

.PHONY: demo test lint bench schemas setup lock lock-check system-libs browser js ros1 clean

demo: $(STAMP)
	$(BIN)/footprobe demo --force

test: lock-check $(STAMP) browser js ros1
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/mypy
	$(BIN)/python -m logformat.codegen --check
	$(BIN)/python -m pytest -m serial --durations=20
	$(BIN)/python -m pytest -m "not serial" -n 2 --dist loadfile --durations=20

bench: $(STAMP)
	$(UV) sync --frozen --extra dev --extra bench
	for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

lint: $(STAMP)
	$(BIN)/ruff check .

# Regenerate logformat/messages from schemas/ after editing a .proto file.
schemas: $(STAMP)
	$(BIN)/python -m logformat.codegen

setup: $(STAMP)

# uv's wheel into .uv/ with the system's pip (3 s); where the system has no pip, a venv of its own (8 s: ensurepip)
$(UV_STAMP):
	@rm -rf .uv
	$(PYTHON) -m pip install -q --disable-pip-version-check --target .uv uv==$(UV_VERSION) 2>/dev/null || \
	  { rm -rf .uv && $(PYTHON) -m venv .uv && .uv/bin/python -m pip install -q --disable-pip-version-check uv==$(UV_VERSION); }
	@test -x $(UV) || { echo "error: uv $(UV_VERSION) did not install into .uv/" >&2; exit 1; }
	@touch $@

# Fails when pyproject.toml and uv.lock disagree: a dependency changed without `make lock`.
lock-check: $(UV_STAMP)
	@$(UV) lock --check || { echo "error: uv.lock does not match pyproject.toml: run 'make lock' and commit uv.lock" >&2; exit 1; }

# Moves every locked package to the newest release that pyproject.toml allows; run it on purpose, test, commit uv.lock.
lock: $(UV_STAMP)
	$(UV) lock --upgrade

$(STAMP): pyproject.toml uv.lock $(UV_STAMP)
	@$(MAKE) --no-print-directory system-libs
	$(UV) sync --frozen --extra dev
	$(BIN)/python -m rig.kernels
	@touch $@

# open3d needs libusb-1.0 at import time; the wheel does not bundle it.
system-libs:
	@if ! ldconfig -p | grep -q 'libusb-1.0.so.0'; then \
	  echo "installing libusb-1.0-0 (needed by open3d)"; \
	  SUDO=$$( [ "$$(id -u)" -eq 0 ] || echo sudo ); \
	  if command -v apt-get >/dev/null; then \
	    $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq libusb-1.0-0; \
	  else echo "error: install libusb-1.0 with your system's package manager" >&2; exit 1; fi; \
	fi

# The exported bags' test decodes them with Foxglove's JavaScript readers (tests/js, pinned by its package-lock).
js:
	@if ! command -v npm >/dev/null; then \
	  echo "installing nodejs and npm (the JavaScript reader test)"; \
	  SUDO=$$( [ "$$(id -u)" -eq 0 ] || echo sudo ); \
	  if command -v apt-get >/dev/null; then \
	    $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq nodejs npm; \
	  else echo "error: install Node.js and npm with your system's package manager" >&2; exit 1; fi; \
	fi
	@test -f tests/js/node_modules/.package-lock.json -a tests/js/node_modules/.package-lock.json -nt tests/js/package-lock.json \
	  || (cd tests/js && npm ci --no-audit --no-fund --loglevel=error)

# The replay viewer's test opens the web viewer in a real browser: Debian's chromium, headless.
browser:
	@if ! command -v chromium >/dev/null; then \
	  echo "installing chromium (the web viewer's browser test)"; \
	  SUDO=$$( [ "$$(id -u)" -eq 0 ] || echo sudo ); \
	  if command -v apt-get >/dev/null; then \
	    $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq chromium; \
	  else echo "chromium not installed: the browser test will be skipped" >&2; fi; \
	fi

# The ROS 1 import's test writes its bag with ROS 1's own library: Debian's python3-rosbag, in the system's python3.
ROS1_PACKAGES := python3-rosbag python3-sensor-msgs python3-geometry-msgs python3-tf2-msgs
ros1:
	@if ! /usr/bin/python3 -c 'import rosbag, sensor_msgs.msg, geometry_msgs.msg, tf2_msgs.msg' 2>/dev/null; then \
	  echo "installing $(ROS1_PACKAGES) (the ROS 1 bag import's test)"; \
	  SUDO=$$( [ "$$(id -u)" -eq 0 ] || echo sudo ); \
	  if command -v apt-get >/dev/null; then \
	    $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $(ROS1_PACKAGES); \
	  else echo "ROS 1's python3-rosbag not installed: the ROS 1 bag test will be skipped" >&2; fi; \
	fi

clean:
	rm -rf $(VENV) .uv .pytest_cache .ruff_cache
