"""Parameter and scenario files: strict loading, errors that name the file and the key."""

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from fts_aerial.core.params import (ParamsError, Switching, gains_from_mapping,
                                    load_ros_parameters, vehicle_from_mapping)
from fts_aerial.core.scenario import load_scenario

from conftest import PARAMS, ROOT


def _vehicle(path):
    return vehicle_from_mapping(load_ros_parameters(path)['vehicle'], str(path))


def _gains(path):
    return gains_from_mapping(load_ros_parameters(path)['gains'], str(path))


def test_shipped_files_load(hover_scenario, flight_scenario):
    assert hover_scenario.vehicle.mass_quad_kg == 0.625
    assert hover_scenario.gains.kp == (1.0, 1.0, 1.2)
    assert [(d.time_s, d.rotor, d.fraction) for d in hover_scenario.damage] == \
        [(10.0, 1, 0.3), (20.0, 2, 0.2)]
    assert flight_scenario.vehicle.cable_length_m == 0.98
    assert flight_scenario.gains.observer.eta_kappa_omega == (20.0, 20.0, 2.0)
    assert _vehicle(PARAMS / 'vehicle_f450.yaml').inertia[2, 2] == 0.0184
    observer = _gains(PARAMS / 'gains_hover.yaml').observer
    assert observer.switching_gain == 10.0
    assert observer.switching is Switching.TANH and str(observer.switching) == 'tanh'


def _write(tmp_path: Path, name: str, doc) -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc) if not isinstance(doc, str) else doc)
    return path


def _vehicle_doc(**changes):
    doc = yaml.safe_load((PARAMS / 'vehicle_hover.yaml').read_text())
    v = doc['/**']['ros__parameters']['vehicle']
    for k, val in changes.items():
        if val is None:
            del v[k]
        else:
            v[k] = val
    return doc


@pytest.mark.parametrize('changes, key, why', [
    ({'mass_quad_kg': None}, 'vehicle.mass_quad_kg', 'missing'),
    ({'mass_quad_kg': -1.0}, 'vehicle.mass_quad_kg', 'must be > 0'),
    ({'cable_length_m': 'long'}, 'vehicle.cable_length_m', 'expected a number'),
    ({'rotor_count': 6}, 'vehicle.rotor_count', 'unknown key'),
    ({'inertia_diag_kg_m2': [0.01, -0.01, 0.02]}, 'vehicle.inertia_diag_kg_m2[1]', 'must be > 0'),
    ({'inertia_diag_kg_m2': None, 'inertia_kg_m2': [1, 2, 0, 2, 1, 0, 0, 0, 1]},
     'vehicle.inertia_kg_m2', 'positive definite'),
    ({'motor_speed_max_rad_s': 100.0}, 'vehicle.motor_speed_max_rad_s', 'hover thrust'),
])
def test_bad_vehicle_names_file_and_key(tmp_path, changes, key, why):
    path = _write(tmp_path, 'v.yaml', _vehicle_doc(**changes))
    with pytest.raises(ParamsError) as info:
        _vehicle(path)
    assert info.value.source == str(path)
    assert info.value.key == key
    assert why in str(info.value)


def test_bad_switching_names_file_and_key(tmp_path):
    doc = yaml.safe_load((PARAMS / 'gains_hover.yaml').read_text())
    doc['/fts/controller']['ros__parameters']['gains']['ftdo']['switching'] = 'sign'
    path = _write(tmp_path, 'g.yaml', doc)
    with pytest.raises(ParamsError) as info:
        _gains(path)
    assert info.value.key == 'gains.ftdo.switching'
    assert 'must be one of sgn, tanh' in str(info.value)


def test_not_yaml_and_missing_file(tmp_path):
    with pytest.raises(ParamsError, match='not valid YAML'):
        _vehicle(_write(tmp_path, 'x.yaml', 'a: [b'))
    with pytest.raises(ParamsError, match='cannot read'):
        _vehicle(tmp_path / 'absent.yaml')


def _scenario_with(tmp_path, **damage_or_keys):
    doc = yaml.safe_load((PARAMS / 'hover_blade_damage.yaml').read_text())
    sc = doc['/**']['ros__parameters']['scenario']
    sc['vehicle_file'] = str(PARAMS / 'vehicle_hover.yaml')
    sc['gains_file'] = str(PARAMS / 'gains_hover.yaml')
    for k, v in damage_or_keys.items():
        if k in ('time_s', 'rotor', 'fraction'):
            sc['damage'][k] = v
        else:
            sc[k] = v
    return _write(tmp_path, 'scenario.yaml', doc)


@pytest.mark.parametrize('change, key', [
    ({'rotor': [5, 2]}, 'scenario.damage.rotor[0]'),
    ({'fraction': [1.2, 0.2]}, 'scenario.damage.fraction[0]'),
    ({'time_s': [-1.0, 20.0]}, 'scenario.damage.time_s[0]'),
    ({'wind': 3.0}, 'scenario.wind'),
    ({'time_s': [10.0]}, 'scenario.damage'),
])
def test_bad_scenario_is_one_line_naming_file_and_key(tmp_path, change, key):
    path = _scenario_with(tmp_path, **change)
    with pytest.raises(ParamsError) as info:
        load_scenario(path)
    assert info.value.key == key
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.sim', str(path), '--quiet'],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and key in lines[0]


def test_unknown_scenario_name():
    with pytest.raises(ParamsError, match='no such scenario'):
        load_scenario('no_such_scenario')


def test_fts_sim_warns_when_plain_differences_meet_the_scenarios_mocap_noise(tmp_path, capsys):
    from fts_aerial.sim.cli import main
    noise = tmp_path / 'noise.yaml'
    noise.write_text('/fts/plant:\n  ros__parameters:\n    scenario:\n      mocap:\n'
                     '        position_noise_std_m: 0.0005\n')
    assert main(['flight_blade_damage', '--duration', '0.2', '--params', str(noise)]) == 0
    err = capsys.readouterr().err
    assert 'fts-sim: warning: the estimator differentiates plainly' in err
    assert '0.500 mm of noise' in err and 'params/estimator_lab.yaml' in err
    # the lab's noise file brings its trackers: no warning; nor without noise
    for extra in (['--params', str(PARAMS / 'mocap_noise_lab.yaml')], []):
        assert main(['flight_blade_damage', '--duration', '0.2', *extra]) == 0
        assert 'warning' not in capsys.readouterr().err
