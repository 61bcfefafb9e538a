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

# The main job: hover with blade damage, all three controllers, recorded, summarised, plotted.
demo: venv
	$(PY) -m fts_aerial.sim hover_blade_damage --controller all \
		--json $(OUT)/demo.json --plot $(OUT)/demo.png --mcap $(OUT)/demo.mcap
	$(PY) -m fts_aerial.analysis.cli $(OUT)/demo.proposed.mcap --quiet --json $(OUT)/demo_bag.json
	@echo "bags: $(OUT)/demo.<controller>.mcap  metrics: $(OUT)/demo.json  figure: $(OUT)/demo.png"

test: venv
	$(PY) -m pytest -q test

bench: venv
	$(PY) bench/bench_closed_loop.py

lint: venv
	$(PY) -m flake8 fts_aerial msg_adapters test bench

clean:
	rm -rf $(OUT) .pytest_cache build *.egg-info
