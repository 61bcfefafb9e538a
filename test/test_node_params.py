"""Strict parameters in every node: a vehicle, gains, estimator, controller or scenario file
with a key removed, misspelt or out of range stops the node (and fts-bringup) at start-up with
one line naming the file and the key, exit code 2; a scenario means to the plant node what it
means to fts-sim."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from fts_aerial.core.node_params import NodeParameters
from fts_aerial.core.params import ParamsError
from fts_aerial.core.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / 'params'


def _without(src: Path, dst: Path, dotted: str, value: object = None) -> Path:
    """``src`` with ``dotted`` (under the first section) removed, or set to ``value``."""
    doc = yaml.safe_load(src.read_text())
    body = next(iter(doc.values()))['ros__parameters']
    *parents, leaf = dotted.split('.')
    for p in parents:
        body = body[p]
    if value is None:
        del body[leaf]
    else:
        body[leaf] = value
    dst.write_text(yaml.safe_dump(doc))
    return dst


def _node_files(node: str, vehicle: Path, tmp: Path) -> list[Path]:
    return {'plant': [vehicle, PARAMS / 'flight_blade_damage.yaml'],
            'estimator': [vehicle, PARAMS / 'estimator.yaml'],
            'controller': [vehicle, PARAMS / 'gains_flight.yaml', PARAMS / 'controller.yaml'],
            'mavlink_bridge': [vehicle], 'viz': [vehicle]}[node]


#: what bringup gives a node on its command line besides the files
OVERRIDES = {'mavlink_bridge': {'url': 'udpout:127.0.0.1:14999'},
             'viz': {'fence_min_m': '[-5.0, -5.0, 0.0]', 'fence_max_m': '[5.0, 5.0, 4.0]'}}


def _builder(node: str):
    from fts_aerial.nodes.controller import controller_config
    from fts_aerial.nodes.estimator import estimator_config
    from fts_aerial.nodes.mavlink_bridge import bridge_config
    from fts_aerial.nodes.plant import plant_config
    from fts_aerial.nodes.viz import viz_config
    return {'plant': plant_config, 'estimator': estimator_config,
            'controller': controller_config, 'mavlink_bridge': bridge_config,
            'viz': viz_config}[node]


@pytest.mark.parametrize('node', ['plant', 'estimator', 'controller', 'mavlink_bridge', 'viz'])
@pytest.mark.parametrize('key', ['cable_length_m', 'mass_payload_kg', 'gravity_m_s2'])
def test_each_node_refuses_a_vehicle_file_without_a_required_key(tmp_path, node, key):
    bad = _without(PARAMS / 'vehicle_f450.yaml', tmp_path / 'vehicle.yaml', f'vehicle.{key}')
    build = _builder(node)
    over = OVERRIDES.get(node, {})
    good = NodeParameters.from_files(f'/fts/{node}', _node_files(node, PARAMS /
                                                                 'vehicle_f450.yaml', tmp_path),
                                     over)
    build(good)  # the shipped files are complete
    with pytest.raises(ParamsError) as err:
        build(NodeParameters.from_files(f'/fts/{node}', _node_files(node, bad, tmp_path), over))
    assert err.value.key == f'vehicle.{key}' and err.value.why.startswith('missing')
    assert str(bad) in str(err.value)


@pytest.mark.parametrize('node, src, dotted, value, key', [
    ('controller', 'gains_flight.yaml', 'gains.k_r', None, 'gains.k_r'),
    ('controller', 'controller.yaml', 'stale_timeout_s', None, 'stale_timeout_s'),
    ('controller', 'controller.yaml', 'failsafe.descent_fraction', 0.9,
     'failsafe.descent_fraction'),
    ('controller', 'controller.yaml', 'stale_timout_s', 0.05, 'stale_timout_s'),
    ('estimator', 'estimator.yaml', 'estimator.swing_alpa', 0.5, 'estimator.swing_alpa'),
    ('plant', 'flight_blade_damage.yaml', 'scenario.mocap.seed', None, 'scenario.mocap.seed'),
    ('plant', 'flight_blade_damage.yaml', 'scenario.damage.rotor', [0],
     'scenario.damage.rotor[0]'),
])
def test_missing_unknown_and_out_of_range_keys_are_named(tmp_path, node, src, dotted, value,
                                                         key):
    files = [tmp_path / src if f.name == src else f
             for f in _node_files(node, PARAMS / 'vehicle_f450.yaml', tmp_path)]
    _without(PARAMS / src, tmp_path / src, dotted, value)
    with pytest.raises(ParamsError) as err:
        _builder(node)(NodeParameters.from_files(f'/fts/{node}', files))
    assert err.value.key == key, err.value


def test_a_scenario_means_the_same_to_the_plant_node_and_to_fts_sim():
    from fts_aerial.nodes.plant import plant_config
    for name in ('flight_mocap_faults', 'hover_blade_damage'):
        scenario = load_scenario(name)
        cfg = plant_config(NodeParameters.from_files(
            '/fts/plant', [scenario.vehicle_file, PARAMS / f'{name}.yaml']))
        assert cfg.world == scenario.world
        assert cfg.vehicle == scenario.vehicle


def test_command_line_overrides_are_read_as_rcl_reads_them():
    p = NodeParameters.from_ros_args('/fts/plant', [
        'plant', '--ros-args', '--params-file', str(PARAMS / 'vehicle_f450.yaml'),
        '--params-file', str(PARAMS / 'flight_blade_damage.yaml'), '-p', 'input:=mavlink',
        '-p', 'mavlink.url:=udpin:127.0.0.1:14999', '-p', 'scenario.mocap.seed:=5'])
    from fts_aerial.nodes.plant import PlantInput, plant_config
    cfg = plant_config(p)
    assert cfg.input is PlantInput.MAVLINK and cfg.mavlink.url == 'udpin:127.0.0.1:14999'
    assert cfg.world.mocap.seed == 5
    assert 'vehicle_f450.yaml' in p.source and '-p input' in p.source


def _env(domain: int) -> dict[str, str]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(domain))
    env.pop('FTS_REALTIME', None)
    return env


@pytest.mark.live
@pytest.mark.parametrize('node', ['plant', 'estimator', 'controller', 'mavlink_bridge', 'viz'])
def test_a_node_started_with_an_incomplete_file_exits_2_naming_file_and_key(tmp_path, node):
    bad = _without(PARAMS / 'vehicle_f450.yaml', tmp_path / 'vehicle.yaml',
                   'vehicle.cable_length_m')
    args = []
    for f in _node_files(node, bad, tmp_path):
        args += ['--params-file', str(f)]
    for name, value in OVERRIDES.get(node, {}).items():
        args += ['-p', f'{name}:={value}']
    proc = subprocess.run([sys.executable, '-m', f'fts_aerial.nodes.{node}', '--ros-args',
                           *args], env=_env(97), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert str(bad) in lines[0] and 'vehicle.cable_length_m: missing' in lines[0]


@pytest.mark.live
def test_bringup_refuses_an_overlay_with_a_misspelt_key_before_starting_a_node(tmp_path):
    overlay = tmp_path / 'typo.yaml'
    overlay.write_text('/fts/controller:\n  ros__parameters:\n    stale_timout_s: 0.05\n')
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.bringup', '--scenario',
                           'flight_blade_damage', '--params', str(overlay), '--duration', '1',
                           '--quiet', '--record', str(tmp_path / 'run')], cwd=ROOT,
                          env=_env(98), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert 'stale_timout_s: unknown key' in proc.stderr and str(overlay) in proc.stderr
    assert ' up (pid' not in proc.stdout  # nothing was started


@pytest.mark.live
@pytest.mark.parametrize('node, override, named', [
    ('recorder', 'flush_perod_s:=0.5', 'flush_perod_s: unknown key'),
    ('recorder', 'flush_period_s:=fast', 'flush_period_s'),
    ('recorder', 'flush_period_s:=7.0', 'flush_period_s'),
    ('replay', 'bag_file:=x.mcap', 'bag_file: unknown key'),
])
def test_knob_nodes_refuse_unknown_mistyped_and_out_of_range_knobs(tmp_path, node, override,
                                                                   named):
    proc = subprocess.run([sys.executable, '-m', f'fts_aerial.nodes.{node}', '--ros-args',
                           '-p', f'output:={tmp_path / "x.mcap"}' if node == 'recorder' else
                           'rate:=1.0', '-p', override], env=_env(99), capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and named in lines[0], proc.stderr
    assert not (tmp_path / 'x.mcap').exists()  # refused before it opened anything
