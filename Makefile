# fts_aerial: one virtual environment (.venv) serves every target.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT := out

# Keep DDS on this machine and off other runs' domains.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 61

.PHONY: venv demo test test-browser bench lint clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py vendor/tf2_msgs/msg/TFMessage.msg vendor/tf2_msgs/CMakeLists.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps -e .
	$(MAKE) --no-print-directory tf2-msgs
	touch $(STAMP)

# /tf's message: from the ROS installation where there is one, else built into .venv from
# vendor/tf2_msgs (the PyPI wheels have no tf2_msgs); its log in build/tf2_msgs.log
TF2_BUILD := build/tf2_msgs
VENV_ABS = $(abspath $(VENV))
.PHONY: tf2-msgs
tf2-msgs:
	@if $(PY) -c "import tf2_msgs.msg" 2>/dev/null; then echo "tf2_msgs: importable"; else \
	  echo "tf2_msgs: building vendor/tf2_msgs into $(VENV) (log: $(TF2_BUILD).log)"; \
	  $(PY) -m pip install --quiet -r vendor/tf2_msgs/requirements.txt && \
	  { command -v cmake >/dev/null || $(PY) -m pip install --quiet cmake; } && \
	  mkdir -p build && rm -rf $(TF2_BUILD) && \
	  { PATH="$(VENV_ABS)/bin:$$PATH" AMENT_PREFIX_PATH="$(VENV_ABS)" \
	    cmake -S vendor/tf2_msgs -B $(TF2_BUILD) -DCMAKE_INSTALL_PREFIX="$(VENV_ABS)" \
	      -DCMAKE_PREFIX_PATH="$(VENV_ABS)" -DPython3_EXECUTABLE="$(VENV_ABS)/bin/python" \
	      -DBUILD_TESTING=OFF && \
	    PATH="$(VENV_ABS)/bin:$$PATH" AMENT_PREFIX_PATH="$(VENV_ABS)" \
	      cmake --build $(TF2_BUILD) -j 2 && cmake --install $(TF2_BUILD); } \
	    > $(TF2_BUILD).log 2>&1 && $(PY) -c "import tf2_msgs.msg" || \
	  { tail -30 $(TF2_BUILD).log; echo "tf2_msgs: the build failed (it needs cmake, gcc, g++" \
	    "and Python's headers; log: $(TF2_BUILD).log)" >&2; exit 1; }; fi

# The main job: hover with blade damage. First the three controllers offline (Table II-style
# comparison, Fig. 4-style figure), then the proposed one through the live ROS 2 graph (plant,
# estimator, controller, recorder over DDS on loopback), recorded, summarised and plotted.
demo: venv
	$(PY) -m fts_aerial.sim hover_blade_damage --controller all \
		--json $(OUT)/offline/metrics.json --plot $(OUT)/offline/compare.png \
		--mcap $(OUT)/offline/hover.mcap
	$(PY) -m fts_aerial.bringup --scenario hover_blade_damage --record $(OUT)/live
	@echo "offline: $(OUT)/offline/  live run: $(OUT)/live/run.mcap, metrics.json, run.png"

# the live tier (the station's page in headless Chromium among it) and, beside it under
# nice 19, the fast tier (test/suite.py)
test: venv browser
	$(PY) test/suite.py -q

# the station's page alone, in headless Chromium against a live sortie (test/test_station.py)
test-browser: venv browser
	$(PY) -m pytest -q -m browser test

# the station's browser tests drive Debian's chromium (Playwright's own download is not used)
.PHONY: browser
browser:
	@if [ -x /usr/bin/chromium ]; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  echo "chromium: installing Debian's chromium for the browser tests"; \
	  { apt-get install -y -q chromium >/dev/null 2>&1 || \
	    { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q chromium >/dev/null 2>&1; }; } \
	  || { echo "make: chromium could not be installed: run apt-get install chromium" >&2; exit 1; }; \
	else echo "make: the browser tests need Chromium at /usr/bin/chromium: run (as root)" \
	  "apt-get install chromium" >&2; exit 1; fi

bench: venv
	$(PY) bench/bench_closed_loop.py
	$(PY) bench/bench_live_latency.py
	$(PY) bench/bench_mavlink.py
	$(PY) bench/bench_executor.py
	$(PY) bench/bench_floor.py
	$(PY) bench/bench_campaign.py

lint: venv
	$(PY) -m flake8 fts_aerial msg_adapters test bench

clean:
	rm -rf $(OUT) .pytest_cache build *.egg-info
