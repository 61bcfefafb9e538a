"""Scenarios, loaded from ROS 2 parameter files (see ``params/*.yaml``).

A scenario names the vehicle and gains files, the initial state, the goal, the duration,
blade-damage events and optional mocap noise.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from fts_aerial.core.estimator import EstimatorParams, estimator_params_from_mapping
from fts_aerial.core.params import (ControllerGains, ParamsError, VehicleParams, _deep_merge,
                                    _Fields, gains_from_mapping, load_ros_parameters,
                                    vehicle_from_mapping)

__all__ = ['DamageEvent', 'MocapModel', 'Scenario', 'load_scenario', 'find_params_file',
           'params_dirs']


@dataclass(frozen=True)
class DamageEvent:
    """At ``time_s`` the blades of rotor ``rotor`` (1..4) are cut by ``fraction`` = Delta H/H."""

    time_s: float
    rotor: int
    fraction: float


@dataclass(frozen=True)
class MocapModel:
    """Simulated motion capture.

    Rate [Hz], white noise on positions [m] and on the orientation (rotation-vector std, rad),
    capture-to-delivery latency [s], RNG seed.
    """

    rate_hz: float = 100.0
    position_noise_std_m: float = 0.0
    orientation_noise_std_rad: float = 0.0
    latency_s: float = 0.0
    seed: int = 0


@dataclass(frozen=True)
class Scenario:
    """Everything one simulated flight needs."""

    name: str
    source: str
    vehicle: VehicleParams
    gains: ControllerGains
    duration_s: float
    initial_position_m: tuple[float, float, float]
    initial_yaw_rad: float
    goal_m: tuple[float, float, float]
    damage: tuple[DamageEvent, ...]
    mocap: MocapModel
    vehicle_file: str
    gains_file: str
    estimator: EstimatorParams
    estimator_file: str | None = None

    def with_duration(self, duration_s: float) -> 'Scenario':
        """Same scenario, another duration."""
        from dataclasses import replace
        return replace(self, duration_s=float(duration_s))


def _section(path: Path, key: str) -> dict[str, Any]:
    params = load_ros_parameters(path)
    if key not in params:
        raise ParamsError(str(path), key, 'missing')
    return params[key]


def params_dirs() -> list[Path]:
    """Directories where parameter files are looked up by name.

    $FTS_PARAMS_PATH (colon-separated), the checkout's ``params/``, then the installed
    ``share/fts_aerial/params``.
    """
    dirs = [Path(p) for p in os.environ.get('FTS_PARAMS_PATH', '').split(os.pathsep) if p]
    dirs.append(Path(__file__).resolve().parents[2] / 'params')
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory('fts_aerial')) / 'params')
    except Exception:  # noqa: BLE001 -- not installed through ament: fine
        pass
    return dirs


def find_params_file(name: str | Path) -> Path:
    """Resolve a path as given if it exists, else ``NAME[.yaml]`` in :func:`params_dirs`."""
    path = Path(name)
    if path.is_file():
        return path
    for base in params_dirs():
        for candidate in (base / path, base / f'{path}.yaml'):
            if candidate.is_file():
                return candidate
    searched = ', '.join(str(d) for d in params_dirs())
    raise ParamsError(str(name), '<file>',
                      f'no such scenario or parameter file (searched {searched})')


def _overlay(base: dict[str, Any], files: Sequence[str | Path], key: str) -> dict[str, Any]:
    """``base`` with the ``key`` mapping of every section of ``files`` merged over it."""
    out = copy.deepcopy(base)
    for file in files:
        params = load_ros_parameters(file)
        if isinstance(params.get(key), dict):
            _deep_merge(out, params[key])
    return out


def load_scenario(name_or_path: str | Path, overlays: Sequence[str | Path] = ()) -> Scenario:
    """Load a scenario file (by path or by name) with its vehicle, gains and estimator files.

    ``overlays`` are further parameter files, applied in order over the scenario, vehicle,
    gains and estimator settings, as ``fts-bringup --params`` gives them to the nodes.
    """
    path = find_params_file(name_or_path)
    source = str(path)
    params = load_ros_parameters(path)
    if overlays:
        params['scenario'] = _overlay(params.get('scenario', {}), overlays, 'scenario')
        source = ' + '.join([source, *map(str, overlays)])
    root = _Fields(params, source, '')
    f = root.sub('scenario')
    vehicle_file = path.parent / f.string('vehicle_file')
    gains_file = path.parent / f.string('gains_file')
    vehicle = vehicle_from_mapping(_overlay(_section(vehicle_file, 'vehicle'), overlays,
                                            'vehicle'), str(vehicle_file))
    gains = gains_from_mapping(_overlay(_section(gains_file, 'gains'), overlays, 'gains'),
                               str(gains_file))
    if f.has('estimator_file'):
        estimator_file: Path | None = path.parent / f.string('estimator_file')
    else:
        try:
            estimator_file = find_params_file('estimator.yaml')
        except ParamsError:
            estimator_file = None
    est_map = {} if estimator_file is None else \
        load_ros_parameters(estimator_file, '/fts/estimator').get('estimator', {})
    estimator = estimator_params_from_mapping(_overlay(est_map, overlays, 'estimator'),
                                              vehicle.cable_length_m,
                                              str(estimator_file or 'estimator defaults'))
    duration = f.number('duration_s', positive=True)
    d = f.sub('damage')
    times = d.vector('time_s', None)
    rotors = d.raw('rotor')
    fractions = d.vector('fraction', None)
    if not isinstance(rotors, list) or not len(rotors) == len(times) == len(fractions):
        raise ParamsError(source, 'scenario.damage', 'time_s, rotor and fraction must be lists '
                          'of the same length')
    events = []
    for i, (t, rotor, frac) in enumerate(zip(times, rotors, fractions)):
        if t < 0.0:
            raise ParamsError(source, f'scenario.damage.time_s[{i}]',
                              f'must be >= 0, got {t}')
        if isinstance(rotor, bool) or not isinstance(rotor, int) or rotor not in (1, 2, 3, 4):
            raise ParamsError(source, f'scenario.damage.rotor[{i}]',
                              f'must be a rotor number 1..4, got {rotor!r}')
        if not 0.0 <= frac < 1.0:
            raise ParamsError(source, f'scenario.damage.fraction[{i}]',
                              f'must lie in [0, 1), got {frac}')
        events.append(DamageEvent(time_s=t, rotor=rotor, fraction=frac))
    d.finish()
    mocap = MocapModel()
    if f.has('mocap'):
        mc = f.sub('mocap')
        seed = mc.raw('seed')
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ParamsError(source, 'scenario.mocap.seed', f'expected an integer, got {seed!r}')
        mocap = MocapModel(rate_hz=mc.number('rate_hz', positive=True, maximum=1000.0),
                           position_noise_std_m=mc.number('position_noise_std_m', minimum=0.0),
                           orientation_noise_std_rad=mc.number('orientation_noise_std_rad',
                                                               minimum=0.0),
                           latency_s=mc.number('latency_s', minimum=0.0, maximum=1.0),
                           seed=seed)
        mc.finish()
    scenario = Scenario(
        name=f.string('name'), source=source, vehicle=vehicle, gains=gains, duration_s=duration,
        initial_position_m=f.vector('initial_position_m', 3),  # type: ignore[arg-type]
        initial_yaw_rad=f.number('initial_yaw_rad'),
        goal_m=f.vector('goal_m', 3),  # type: ignore[arg-type]
        damage=tuple(sorted(events, key=lambda e: e.time_s)), mocap=mocap,
        vehicle_file=str(vehicle_file), gains_file=str(gains_file), estimator=estimator,
        estimator_file=None if estimator_file is None else str(estimator_file))
    f.finish()
    root.finish()
    return scenario
