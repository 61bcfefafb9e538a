"""Shared fixtures: the shipped parameter files and one offline run per scenario/controller.

Nothing here imports rclpy: a test of the pure core runs without it (``pytest -m "not live"`` is
the fast tier; the ``live`` marker, named in setup.cfg, marks every test over real DDS).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / 'params'

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', '62')

pytest_plugins = ('pytester',)  # test_stall_monitor.py runs sessions of its own


def pytest_configure(config):
    """The stall evidence of every live test (stall_plugin.py)."""
    from stall_plugin import StallPlugin
    config.pluginmanager.register(StallPlugin(), 'fts-stall-evidence')


@pytest.fixture(autouse=True)
def _no_graph_outlives_its_test():
    """A live test that fails midway must not leave its nodes running into the next ones.

    Only a session that imported live_helpers can have started any: the others are left
    without rclpy.
    """
    yield
    helpers = sys.modules.get('live_helpers')
    if helpers is not None:
        helpers.Bringup.stop_leftovers()


@pytest.fixture(scope='session')
def hover_scenario():
    from fts_aerial.core.scenario import load_scenario
    return load_scenario(PARAMS / 'hover_blade_damage.yaml')


@pytest.fixture(scope='session')
def flight_scenario():
    from fts_aerial.core.scenario import load_scenario
    return load_scenario(PARAMS / 'flight_blade_damage.yaml')


@pytest.fixture(scope='session')
def vehicle(hover_scenario):
    return hover_scenario.vehicle


@dataclass(frozen=True)
class SharedFlight:
    """A live flight that several tests read: its run folder, bringup's exit code and output."""

    folder: Path
    code: int
    output: str

    @property
    def bag(self) -> Path:
        return self.folder / 'run.mcap'


@pytest.fixture(scope='session')
def fault_flight(tmp_path_factory):
    """params/flight_mocap_faults.yaml flown once by ``fts-bringup --profile sim``.

    20 s through lab noise, a dropout, an occlusion and random frame loss, for the tests that
    only read its bag, metrics and logs; each asserts the flight ended well itself.
    """
    from live_helpers import Bringup, fresh_domain
    folder = tmp_path_factory.mktemp('fault_flight') / 'live'
    run = Bringup(['--profile', 'sim', '--scenario', 'flight_mocap_faults'], fresh_domain(),
                  folder)
    code = run.wait(timeout=180)
    return SharedFlight(folder, code, run.output())


_RUNS: dict = {}


def run_metrics(scenario, controller):
    """Metrics and log of one offline run, computed once per session."""
    key = (scenario.name, controller)
    if key not in _RUNS:
        from fts_aerial.analysis.series import series_from_log
        from fts_aerial.core.metrics import DamageMark, compute_metrics
        from fts_aerial.sim.runner import run_closed_loop
        log = run_closed_loop(scenario, controller, keep_mocap=True)
        marks = [DamageMark(d.time_s, d.rotor, d.fraction) for d in scenario.damage]
        series = series_from_log(log, marks)
        _RUNS[key] = (compute_metrics(series.flight(), scenario=scenario.name,
                                      controller=controller, wall_time_s=log.wall_time_s), log)
    return _RUNS[key]


def sortie_campaign_spec(folder: Path) -> Path:
    """A one-run campaign over params/ground_sortie.yaml (healthy rotors), in ``folder``."""
    spec = Path(folder) / 'sorties.yaml'
    spec.write_text(f"""/**:
  ros__parameters:
    campaign:
      name: sorties
      scenario_file: {PARAMS / 'ground_sortie.yaml'}
      duration_s: 60.0
      controllers: [proposed]
      seeds: 1
      cases:
        healthy:
          time_s: 5.0
          fraction:
            rotor_1: {{start: 0.0, stop: 0.0, step: 0.05}}
""")
    return spec
