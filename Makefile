# The README's two entry points. Both build .venv on first use (Python 3.12 via pyenv, see .python-version).
SHELL := /bin/bash
PY ?= python3.12
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export HF_HUB_OFFLINE ?= 1
export TOKENIZERS_PARALLELISM := false

.PHONY: setup sysdeps demo test lint bench clean

# Debian packages: headless MuJoCo rendering (EGL, OSMesa) and the FFmpeg 5 libraries torchcodec loads to
# decode LeRobot videos (without them it falls back to PyAV with a long warning). Skipped when present.
SYS_PKGS := libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 libglu1-mesa \
	libavutil57 libavcodec59 libavformat59 libavdevice59 libavfilter8 libswscale6 libswresample4
sysdeps:
	@missing=$$(for p in $(SYS_PKGS); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages: $$missing"; \
	  SUDO=$$([ "$$(id -u)" = 0 ] || echo sudo); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null || { echo "need $(PY): install Python 3.12 (pyenv install 3.12.1)"; exit 1; }
	@[ -x $(BIN)/python ] || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# One resolver run for everything, so mujoco stays < 4 (metaworld breaks on 4.x).
	$(BIN)/pip install -q -e ".[dev]"
	@touch $(STAMP)

setup: sysdeps $(STAMP)

demo: setup
	$(BIN)/python -m cqnas_lerobot.demo

# Two pytest workers (pytest-xdist), one per core; a test file stays on one worker (its module fixtures, e.g.
# the experiment scripts' shared runs, are built once). TEST_WORKERS=0: one process.
TEST_WORKERS ?= 2
test: setup lint
	$(BIN)/python -m pytest -q -ra $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadfile)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: setup
	$(BIN)/python bench/env_speed.py

clean:
	rm -rf $(VENV) outputs
