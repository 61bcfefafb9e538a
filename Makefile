# fts_aerial: one virtual environment (.venv) serves every target.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT := out

# Keep DDS on this machine and off other runs' domains.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 61

.PHONY: venv demo test bench lint clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps -e .
	touch $(STAMP)

# The main job: hover with blade damage. First the three controllers offline (Table II-style
# comparison, Fig. 4-style figure), then the proposed one through the live ROS 2 graph (plant,
# estimator, controller, recorder over DDS on loopback), recorded, summarised and plotted.
demo: venv
	$(PY) -m fts_aerial.sim hover_blade_damage --controller all \
		--json $(OUT)/offline/metrics.json --plot $(OUT)/offline/compare.png \
		--mcap $(OUT)/offline/hover.mcap
	$(PY) -m fts_aerial.bringup --scenario hover_blade_damage --record $(OUT)/live
	@echo "offline: $(OUT)/offline/  live run: $(OUT)/live/run.mcap, metrics.json, run.png"

# the live tier and, beside it under nice 19, the fast tier (test/suite.py)
test: venv
	$(PY) test/suite.py -q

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
