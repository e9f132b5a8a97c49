# Set-up on a fresh machine: `make sim` (the main job on the twin) and `make test`.
VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
# torch and torchvision are pinned to the builds that lie on the lab machines' local disk,
# so pip never pulls a second multi-GB build.
TORCH   := torch==2.14.1 torchvision==0.29.1

# MuJoCo renders offscreen through EGL when there is no display.
ifeq ($(DISPLAY),)
export MUJOCO_GL ?= egl
endif

NODE_STAMP := tests/browser/node_modules/.installed

.PHONY: install sim test bench soak clean

install: $(STAMP) $(NODE_STAMP)

$(STAMP): pyproject.toml Makefile
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q $(TORCH)
	$(PY) -m pip install -q -e '.[dev]'
	# ultralytics drags in opencv-python (GUI build) beside the headless one; both own cv2/,
	# so remove the GUI build and reinstall the headless files last.
	$(PY) -m pip uninstall -y -q opencv-python || true
	$(PY) -m pip install -q --force-reinstall --no-deps opencv-python-headless
	$(PY) -c "import cv2, mujoco, mink, h5py, torch, viser, zenoh, pyrealsense2, ultralytics, aiohttp, av, pyarrow, xdist"
	touch $(STAMP)

# The WebXR emulator (IWER) for the headset-page browser tests; skipped without npm.
$(NODE_STAMP): tests/browser/package.json tests/browser/package-lock.json
	if command -v npm >/dev/null; then npm ci --prefix tests/browser --no-audit --no-fund \
	  && touch $(NODE_STAMP); else echo "npm not found: browser tests will be skipped"; fi

sim: install
	$(VENV)/bin/teleop-app --sim

# Two workers: most tests wait on a browser, a server or a child process, so two share the
# 2 cores of a lab machine well (about 15 instead of 21 minutes). A test file runs whole on
# one worker, so a module's fixtures are built once. `make test TEST_WORKERS=0` runs serially.
TEST_WORKERS ?= 2

test: install
	$(PY) -m pytest -q $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadfile)

bench: install
	$(PY) -m benchmarks.run
	$(PY) -m benchmarks.teleop
	$(PY) -m benchmarks.bus
	$(PY) -m benchmarks.dashboard_clients
	$(PY) -m benchmarks.xr_video
	$(PY) -m benchmarks.four_cameras --out benchmarks/results_four_cameras.json
	# Side by side with real-stanford/diffusion_policy: set DP_REFERENCE_DIR to a checkout
	# (skipped without one).
	$(PY) -m benchmarks.reference_dp --out benchmarks/results_reference_dp.json

# 30 minutes of a lab session's load on the twin (tests/reliability/soak.py; not in CI).
soak: install
	MUJOCO_GL=egl $(PY) -m tests.reliability.soak --minutes 30 --out soak

clean:
	rm -rf $(VENV) .pytest_cache
