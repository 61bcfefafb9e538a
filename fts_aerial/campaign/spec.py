"""Campaign files: many runs of one base scenario, enumerated in a fixed order.

A campaign file is ROS 2 parameter YAML like the scenarios, read as strictly (a missing,
unknown or mistyped key raises :class:`~fts_aerial.core.params.ParamsError` naming the file and
the key)::

    /**:
      ros__parameters:
        campaign:
          name: damage_envelope             # letters, digits, _ . -: the output folder's name
          scenario_file: ../hover.yaml      # the base scenario, relative to this file
          params_files: [../mocap_noise_lab.yaml]   # optional overlays, as fts-sim --params
          duration_s: 20.0
          initial_position_m: [0.0, 0.0, 1.5]       # optional, replaces the base scenario's
          goal_m: [0.0, 0.0, 1.5]                   # optional, replaces the base scenario's
          controllers: [proposed, pd_ftdo, ec]
          seeds: 3                          # a count (seeds 0..n-1) or a list of seeds
          stop_box_m: 50.0                  # optional (50 m): leaving it ends a run, diverged
          cases:                            # in file order; each damages one rotor or more
            one_rotor:
              time_s: 5.0                   # the damage instant [s from take-off]
              fraction:                     # Delta H / H per rotor (numbered as Remark 2)
                rotor_1: {start: 0.0, stop: 0.6, step: 0.05}
            opposite_cut:
              time_s: 0.0
              cut_m: {rotor_1: 0.01, rotor_3: 0.01}   # Delta H [m]: / vehicle.propeller_radius_m
          estimators: [alpha_beta, fusing]  # optional: each run with each (docs/estimation.md)
          parameters:                       # optional: the vehicle and mocap of every run
            payload_mass_kg: [0.1, 0.18]
            mocap_latency_s: 0.006
            mocap_rate_hz: [100.0, 30.0]
          vehicle_spread:                   # optional: the vehicle as built, drawn per seed
            relative: {mass_quad_kg: 0.03, inertia_kg_m2: 0.1, thrust_coeff: 0.05}
            com_offset_m: 0.005             # std of the centre of mass's x and y offset [m]
          recovery:                         # optional; the defaults shown
            window_s: 5.0                   # over the last window_s of the run:
            position_error_m: 0.1           #   |gamma - gamma_d| below this
            swing_deg: 15.0                 #   |theta_x|, |theta_y| below this
            altitude_drop_m: 1.0            # never more than this below the start altitude
            altitude_mae_m: 0.5             # recovered_alt_mae: mean |z - z_d| over the window

Every sampled value (a rotor's fraction or cut, ``time_s``, each of ``parameters``) is a
number, a list of numbers, or a grid ``{start, stop, step}`` (``stop`` included when it lies on
the grid); an empty range is an error. A case's runs are the product of its rotors' values
(rotor 1 slowest), its times and the parameters (in :data:`PARAM_KEYS` order), and the
campaign's runs are, in this order: the cases in file order, the controllers in file order,
the estimators in file order (with ``estimators``; else the base scenario's estimator flies
every run), the grid points of the case, the seeds. The seed is the mocap noise's (the world
model's RNG).

``vehicle_spread`` draws the vehicle the plant flies around the vehicle file's (which the
controllers keep as their model): each quantity of ``relative`` (:data:`SPREAD_KEYS`) times
1 + s n, n standard normal held to +-3, and the centre of mass's x and y offset with std
``com_offset_m``; one draw per seed (the same vehicle for every case and controller of a
seed), recorded in the ``true_*`` columns of :data:`PARAM_KEYS` (the vehicle file's values
without a spread).

Run ids are ``CASE/CONTROLLER/sSEED``, with ``/ESTIMATOR`` after the controller where the
campaign lists ``estimators`` and ``/gPOINT`` before the seed where a case has more than one
grid point: the same for a file on every engine and every resume.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import re
import textwrap
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from fts_aerial.core.autopilot import THRUST_HOVER
from fts_aerial.core.controllers import CONTROLLERS
from fts_aerial.core.effects import effects_mapping
from fts_aerial.core.params import ControllerGains, Fields, ParamsError, VehicleParams, \
    load_ros_parameters
from fts_aerial.core.world import DamageEvent
from fts_aerial.core.scenario import Scenario, controller_settings, find_params_file, \
    load_scenario, params_dirs

__all__ = ['RunSpec', 'Recovery', 'Campaign', 'load_campaign', 'export_run',
           'builtin_campaigns', 'PARAM_KEYS', 'ROTORS', 'SPREAD_KEYS', 'TRUE_KEYS']

ROTORS = (1, 2, 3, 4)

#: the keys of every run's ``params``, in this order (also the runs.parquet columns')
PARAM_KEYS = ('damage_fraction_1', 'damage_fraction_2', 'damage_fraction_3',
              'damage_fraction_4', 'event_time_s', 'payload_mass_kg', 'cable_length_m',
              'mocap_position_noise_std_m', 'mocap_orientation_noise_std_rad',
              'mocap_latency_s', 'true_mass_quad_kg', 'true_mass_payload_kg',
              'true_cable_length_m', 'true_inertia_xx_kg_m2', 'true_inertia_yy_kg_m2',
              'true_inertia_zz_kg_m2', 'true_thrust_coeff', 'true_torque_coeff',
              'true_arm_length_m', 'true_com_offset_x_m', 'true_com_offset_y_m',
              'mocap_rate_hz')

#: the quantities a ``vehicle_spread`` may spread (``relative``), and the ``true_*`` keys
SPREAD_KEYS = ('mass_quad_kg', 'mass_payload_kg', 'cable_length_m', 'inertia_kg_m2',
               'thrust_coeff', 'torque_coeff', 'arm_length_m')
TRUE_KEYS = tuple(k for k in PARAM_KEYS if k.startswith('true_'))

#: the campaign's ``parameters`` (the keys of :data:`PARAM_KEYS` after the damage), with
#: their ranges as :meth:`Fields.number` takes them
_PARAMETERS: dict[str, dict[str, Any]] = {
    'payload_mass_kg': {'positive': True},
    'cable_length_m': {'positive': True},
    'mocap_position_noise_std_m': {'minimum': 0.0, 'maximum': 1.0},
    'mocap_orientation_noise_std_rad': {'minimum': 0.0, 'maximum': 1.0},
    'mocap_latency_s': {'minimum': 0.0, 'maximum': 1.0},
    'mocap_rate_hz': {'minimum': 1.0, 'maximum': 1000.0},
}

_NAME = re.compile(r'^[A-Za-z0-9_.-]+$')

#: more runs than this in one campaign file is taken for a typo in a grid
MAX_RUNS = 10_000_000


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign.

    Attributes:
        run_id: stable name, e.g. ``fig7a_opposite/proposed/s003`` (see the module docstring).
        index: position in the campaign's enumeration order (0..N-1).
        case: the case's name.
        controller: ``proposed``, ``pd_ftdo`` or ``ec``.
        seed: the mocap model's seed.
        params: every sampled value, keyed by :data:`PARAM_KEYS` (the same keys for every run):
            the damage fraction Delta H / H of each rotor (0: not damaged), the damage instant
            [s], payload mass [kg], cable length [m], mocap noise (position [m], orientation
            [rad]), latency [s] and rate [Hz].
    """

    run_id: str
    index: int
    case: str
    controller: str
    seed: int
    params: dict[str, float]
    #: ``alpha_beta`` or ``fusing`` (the campaign's ``estimators``; else the base scenario's)
    estimator: str = 'alpha_beta'


@dataclass(frozen=True)
class Recovery:
    """When a run counts as recovered (the issue's defaults).

    Over the last ``window_s`` [s]: |gamma - gamma_d| < ``position_error_m`` [m] and
    max(|theta_x|, |theta_y|) < ``swing_deg`` [deg]; over the whole run the altitude never
    more than ``altitude_drop_m`` [m] below the start; not diverged. ``recovered_alt_mae``
    is the criterion of published recovery rates: mean |z - z_d| <= ``altitude_mae_m`` [m]
    over the same window.
    """

    window_s: float = 5.0
    position_error_m: float = 0.1
    swing_deg: float = 15.0
    altitude_drop_m: float = 1.0
    altitude_mae_m: float = 0.5


@dataclass(frozen=True)
class Campaign:
    """A loaded campaign: its runs and what turns each into a scenario.

    Plain frozen dataclasses and tuples, so it pickles (to worker processes or a Dask
    cluster). ``base`` is the base scenario with the campaign's duration, initial position and
    goal and its stop box; :meth:`scenario` puts a run's values into it.
    """

    name: str
    source: str
    runs: tuple[RunSpec, ...]
    base: Scenario
    duration_s: float
    recovery: Recovery
    cases: tuple[str, ...]
    controllers: tuple[str, ...]
    seeds: tuple[int, ...]
    #: the ``estimators`` the campaign lists (empty: the base scenario's flies every run)
    estimators: tuple[str, ...] = ()
    #: the ``vehicle_spread``: relative std per quantity of :data:`SPREAD_KEYS`, and the
    #: centre of mass's offset std [m]; None: the vehicle as its file says
    spread: tuple[dict[str, float], float] | None = None

    @property
    def stop_box_m(self) -> float:
        """Half width of the box around the initial position that a run must not leave [m]."""
        assert self.base.stop_box_m is not None
        return self.base.stop_box_m

    @property
    def scenario_seconds(self) -> float:
        """Simulated time of all runs [s]."""
        return self.duration_s * len(self.runs)

    def run(self, run_id: str) -> RunSpec:
        """The run named ``run_id`` (ParamsError if the campaign has none)."""
        for run in self.runs:
            if run.run_id == run_id:
                return run
        raise ParamsError(self.source, 'run_id', f'campaign {self.name} has no run {run_id!r} '
                          f'(its first is {self.runs[0].run_id!r})')

    def scenario(self, run: RunSpec) -> Scenario:
        """The run as a :class:`Scenario`: the base with the run's vehicle, damage and mocap.

        A damage event for each rotor with a fraction above 0, at ``event_time_s``; the
        estimator's nominal cable length follows the run's.
        """
        p = run.params
        base = self.base
        vehicle = replace(base.vehicle, mass_payload_kg=p['payload_mass_kg'],
                          cable_length_m=p['cable_length_m'])
        damage = tuple(DamageEvent(time_s=p['event_time_s'], rotor=rotor,
                                   fraction=p[f'damage_fraction_{rotor}'])
                       for rotor in ROTORS if p[f'damage_fraction_{rotor}'] > 0.0)
        mocap = replace(base.mocap, seed=run.seed,
                        position_noise_std_m=p['mocap_position_noise_std_m'],
                        orientation_noise_std_rad=p['mocap_orientation_noise_std_rad'],
                        latency_s=p['mocap_latency_s'], rate_hz=p['mocap_rate_hz'])
        truth = None if self.spread is None else replace(
            vehicle, mass_quad_kg=p['true_mass_quad_kg'],
            mass_payload_kg=p['true_mass_payload_kg'], cable_length_m=p['true_cable_length_m'],
            inertia_kg_m2=_scaled_inertia(vehicle.inertia_kg_m2, (
                p['true_inertia_xx_kg_m2'], p['true_inertia_yy_kg_m2'],
                p['true_inertia_zz_kg_m2'])),
            thrust_coeff=p['true_thrust_coeff'], torque_coeff=p['true_torque_coeff'],
            arm_length_m=p['true_arm_length_m'])
        com = (p['true_com_offset_x_m'], p['true_com_offset_y_m'])
        return replace(base, name=f'{self.name}/{run.run_id}', vehicle=vehicle, damage=damage,
                       mocap=mocap, true_vehicle=truth,
                       com_offset_m=com if self.spread is not None else (0.0, 0.0),
                       estimator=replace(base.estimator, cable_length_m=p['cable_length_m'],
                                         kind=run.estimator))

    def fingerprint(self) -> str:
        """SHA-256 of what the rows depend on (not of file names): equal campaigns, equal rows."""
        base = replace(self.base, source='', vehicle_file='', gains_file='',
                       estimator_file=None, controller_file=None)
        text = json.dumps({
            'name': self.name, 'base': repr(base), 'duration_s': self.duration_s,
            'stop_box_m': self.stop_box_m, 'recovery': repr(self.recovery),
            'runs': [[r.run_id, r.case, r.controller, r.estimator, r.seed,
                      [r.params[k] for k in PARAM_KEYS]]
                     for r in self.runs], 'spread': repr(self.spread)}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()


# --------------------------------------------------------------------------------------------
# loading


def _campaign_dirs() -> list[Path]:
    return [d / 'campaigns' for d in params_dirs()]


def builtin_campaigns() -> list[str]:
    """Names of the built-in campaigns (``params/campaigns/*.yaml``)."""
    names: set[str] = set()
    for folder in _campaign_dirs():
        if folder.is_dir():
            names.update(p.stem for p in folder.glob('*.yaml'))
    return sorted(names)


def _find(spec: str | Path) -> Path:
    path = Path(spec)
    if path.is_file():
        return path
    text = str(spec)
    if path.suffix == '' and os.sep not in text and '/' not in text:
        for folder in _campaign_dirs():
            candidate = folder / f'{text}.yaml'
            if candidate.is_file():
                return candidate
        raise ParamsError(text, '<file>', 'no such campaign file, nor a built-in campaign '
                          f'(built-in: {", ".join(builtin_campaigns()) or "none"})')
    raise ParamsError(text, '<file>', 'no such campaign file')


def _check_range(source: str, key: str, value: float, rule: Mapping[str, Any]) -> float:
    """``value`` against ``rule`` (positive / minimum / maximum / below: strict upper bound)."""
    if rule.get('positive') and not value > 0.0:
        raise ParamsError(source, key, f'must be > 0, got {value}')
    if 'minimum' in rule and value < rule['minimum']:
        raise ParamsError(source, key, f'must be >= {rule["minimum"]}, got {value}')
    if 'maximum' in rule and value > rule['maximum']:
        raise ParamsError(source, key, f'must be <= {rule["maximum"]}, got {value}')
    if 'below' in rule and not value < rule['below']:
        raise ParamsError(source, key, f'must be < {rule["below"]}, got {value}')
    return value


def _values(f: Fields, name: str, **rule: Any) -> tuple[float, ...]:
    """A sampled value: a number, a non-empty list of numbers or a grid {start, stop, step}."""
    raw = f.raw(name)
    key = f.key(name)
    if isinstance(raw, Mapping):
        g = Fields(raw, f.source, key + '.')
        start, stop = g.number('start'), g.number('stop')
        step = g.number('step', positive=True)
        g.finish()
        if stop < start:
            raise ParamsError(f.source, key, f'empty range: stop {stop} is below start {start}')
        count = int(math.floor((stop - start) / step + 1e-9)) + 1
        if count > MAX_RUNS:
            raise ParamsError(f.source, key, f'{count} grid points: more than {MAX_RUNS}')
        values = tuple(round(start + k * step, 12) for k in range(count))
        for k, value in enumerate(values):
            _check_range(f.source, f'{key} (grid point {k}: {value})', value, rule)
        return values
    if isinstance(raw, list):
        if not raw:
            raise ParamsError(f.source, key, 'empty list: give at least one value')
        values = f.vector(name, None)
        if len(set(values)) != len(values):
            raise ParamsError(f.source, key, f'lists a value twice: {list(values)}')
        for k, value in enumerate(values):
            _check_range(f.source, f'{key}[{k}]', value, rule)
        return values
    return (_check_range(f.source, key, f.number(name), rule),)


def _name(f: Fields, key: str, value: Any) -> str:
    if not isinstance(value, str) or not _NAME.match(value):
        raise ParamsError(f.source, key, f'must be a name of letters, digits, _ . or -, '
                          f'got {value!r}')
    return value


def _strings(f: Fields, name: str) -> tuple[str, ...]:
    raw = f.raw(name)
    if not isinstance(raw, list) or not raw or not all(isinstance(v, str) for v in raw):
        raise ParamsError(f.source, f.key(name), 'expected a non-empty list of strings')
    return tuple(raw)


def _choices(f: Fields, key: str, allowed: tuple[str, ...], what: str) -> tuple[str, ...]:
    """The list ``key`` of names, each one of ``allowed`` and none twice."""
    names = _strings(f, key)
    for i, name in enumerate(names):
        if name not in allowed:
            raise ParamsError(f.source, f'{f.key(key)}[{i}]',
                              f'must be one of {", ".join(allowed)}, got {name!r}')
    if len(set(names)) != len(names):
        raise ParamsError(f.source, f.key(key), f'lists {what} twice: {list(names)}')
    return names


def _controllers(f: Fields) -> tuple[str, ...]:
    return _choices(f, 'controllers', tuple(CONTROLLERS), 'a controller')


def _estimators(f: Fields) -> tuple[str, ...]:
    """The campaign's ``estimators`` (empty without the key)."""
    from fts_aerial.core.estimator import ESTIMATOR_KINDS
    return _choices(f, 'estimators', ESTIMATOR_KINDS, 'an estimator') \
        if f.has('estimators') else ()


def _seeds(f: Fields) -> tuple[int, ...]:
    raw = f.raw('seeds')
    key = f.key('seeds')
    if isinstance(raw, int) and not isinstance(raw, bool):
        if raw < 1:
            raise ParamsError(f.source, key, f'a seed count must be >= 1, got {raw}')
        return tuple(range(raw))
    if not isinstance(raw, list) or not raw or \
            not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in raw):
        raise ParamsError(f.source, key, 'expected a count >= 1 or a non-empty list of '
                          f'integers >= 0, got {raw!r}')
    if len(set(raw)) != len(raw):
        raise ParamsError(f.source, key, f'lists a seed twice: {raw}')
    return tuple(raw)


def _recovery(f: Fields, duration_s: float) -> Recovery:
    if not f.has('recovery'):
        return Recovery()
    r = f.sub('recovery')
    defaults = Recovery()
    values = {name: r.number(name, positive=True) if r.has(name) else getattr(defaults, name)
              for name in ('window_s', 'position_error_m', 'swing_deg', 'altitude_drop_m',
                           'altitude_mae_m')}
    r.finish()
    if values['window_s'] > duration_s:
        raise ParamsError(f.source, r.key('window_s'), f'longer than the runs '
                          f'({values["window_s"]} s > duration_s {duration_s} s)')
    return Recovery(**values)


def _case_axes(f: Fields, name: str, vehicle: VehicleParams, duration_s: float
               ) -> list[tuple[str, tuple[float, ...]]]:
    """The damage axes of a case: (params key, values) per rotor named, then the time."""
    c = f.sub(name)
    if c.has('fraction') and c.has('cut_m'):
        raise ParamsError(f.source, c.key('cut_m'), 'give the damage as fraction or as cut_m, '
                          'not both')
    if not (c.has('fraction') or c.has('cut_m')):
        raise ParamsError(f.source, c.key('fraction'), 'missing: a case damages at least one '
                          'rotor (a healthy baseline: a fraction of 0.0)')
    axes: list[tuple[str, tuple[float, ...]]] = []
    if c.has('fraction'):
        d = c.sub('fraction')
        for rotor in ROTORS:
            if d.has(f'rotor_{rotor}'):
                axes.append((f'damage_fraction_{rotor}',
                             _values(d, f'rotor_{rotor}', minimum=0.0, below=1.0)))
    else:
        d = c.sub('cut_m')
        radius = vehicle.propeller_radius_m
        if radius is None:
            raise ParamsError(f.source, c.key('cut_m'), 'a cut needs the propeller radius: '
                              'the vehicle file gives no propeller_radius_m')
        for rotor in ROTORS:
            if d.has(f'rotor_{rotor}'):
                cuts = _values(d, f'rotor_{rotor}', minimum=0.0, below=radius)
                # Delta H / H: the cut over the propeller radius (Remark 2)
                axes.append((f'damage_fraction_{rotor}', tuple(cut / radius for cut in cuts)))
    if not axes:
        raise ParamsError(f.source, d.key('rotor_1'), 'missing: name at least one of '
                          'rotor_1 .. rotor_4')
    d.finish()
    axes.append(('event_time_s', _values(c, 'time_s', minimum=0.0, below=duration_s)))
    c.finish()
    return axes


def _parameter_axes(f: Fields, base: Scenario) -> list[tuple[str, tuple[float, ...]]]:
    """The campaign's ``parameters`` (each value, list or grid; the base's where not given)."""
    if f.has('parameters'):
        given = f.sub('parameters')
    else:
        given = Fields({}, f.source, f.key('parameters.'))
    defaults = {'payload_mass_kg': base.vehicle.mass_payload_kg,
                'cable_length_m': base.vehicle.cable_length_m,
                'mocap_position_noise_std_m': base.mocap.position_noise_std_m,
                'mocap_orientation_noise_std_rad': base.mocap.orientation_noise_std_rad,
                'mocap_latency_s': base.mocap.latency_s,
                'mocap_rate_hz': base.mocap.rate_hz}
    axes = []
    for key, rule in _PARAMETERS.items():
        values = _values(given, key, **rule) if given.has(key) else (defaults[key],)
        axes.append((key, values))
    given.finish()
    vehicle = base.vehicle
    for mass in dict(axes)['payload_mass_kg']:
        heavier = replace(vehicle, mass_payload_kg=mass)
        if heavier.max_thrust_n <= heavier.hover_thrust_n:
            raise ParamsError(f.source, given.key('payload_mass_kg'), f'{mass} kg: four rotors '
                              f'at full speed give {heavier.max_thrust_n:.2f} N, less than the '
                              f'hover thrust {heavier.hover_thrust_n:.2f} N')
    return axes


def _spread(f: Fields, vehicle: VehicleParams) -> tuple[dict[str, float], float] | None:
    """The campaign's ``vehicle_spread`` (None without one)."""
    if not f.has('vehicle_spread'):
        return None
    s = f.sub('vehicle_spread')
    relative: dict[str, float] = {}
    if s.has('relative'):
        r = s.sub('relative')
        for key in SPREAD_KEYS:
            if r.has(key):
                relative[key] = r.number(key, minimum=0.0, maximum=0.3)
        r.finish()
    com = s.number('com_offset_m', minimum=0.0, maximum=0.1 * vehicle.arm_length_m) \
        if s.has('com_offset_m') else 0.0
    s.finish()
    return relative, com


def _truth(vehicle: VehicleParams, params: Mapping[str, float],
           spread: tuple[dict[str, float], float] | None, seed: int) -> dict[str, float]:
    """The ``true_*`` values of a run: the vehicle as built (one draw per seed)."""
    nominal = {'mass_quad_kg': vehicle.mass_quad_kg, 'mass_payload_kg': params['payload_mass_kg'],
               'cable_length_m': params['cable_length_m'],
               'thrust_coeff': vehicle.thrust_coeff, 'torque_coeff': vehicle.torque_coeff,
               'arm_length_m': vehicle.arm_length_m}
    j = [vehicle.inertia_kg_m2[i][i] for i in range(3)]
    relative, com_std = spread if spread is not None else ({}, 0.0)
    # one stream per seed, drawn in a fixed order whatever the spread names
    n = np.clip(np.random.default_rng(np.random.SeedSequence([int(seed), 0x5BEAD])
                                      ).standard_normal(11), -3.0, 3.0)
    out = {}
    for i, key in enumerate(('mass_quad_kg', 'mass_payload_kg', 'cable_length_m', 'thrust_coeff',
                             'torque_coeff', 'arm_length_m')):
        out[f'true_{key}'] = nominal[key] * (1.0 + relative.get(key, 0.0) * n[i])
    s = relative.get('inertia_kg_m2', 0.0)
    for i, axis in enumerate('xyz'):
        out[f'true_inertia_{axis}{axis}_kg_m2'] = j[i] * (1.0 + s * n[6 + i])
    out['true_com_offset_x_m'] = com_std * n[9]
    out['true_com_offset_y_m'] = com_std * n[10]
    return {k: float(v) for k, v in out.items()}


def _scaled_inertia(inertia: tuple, diagonal: tuple[float, float, float]) -> tuple:
    """``inertia`` with its diagonal replaced (the off-diagonal terms kept) [kg m^2]."""
    return tuple(tuple(diagonal[i] if i == k else float(inertia[i][k]) for k in range(3))
                 for i in range(3))


def _beside(path: Path, name: str) -> Path:
    """``name`` relative to the folder of ``path`` (``..`` folded away), or absolute."""
    return Path(os.path.normpath(path.parent / name))


def load_campaign(spec: str | Path) -> Campaign:
    """Load a campaign file, or the built-in campaign of that name (``params/campaigns/``).

    Strict: a missing, unknown, mistyped or out-of-range key, an empty range or an unknown
    name raises :class:`ParamsError` naming the file and the key.
    """
    path = _find(spec)
    source = str(path)
    root = Fields(load_ros_parameters(path), source, '')
    f = root.sub('campaign')
    name = _name(f, f.key('name'), f.raw('name'))
    scenario_file = _beside(path, f.string('scenario_file'))
    overlays = [_beside(path, p) for p in _strings(f, 'params_files')] \
        if f.has('params_files') else []
    duration = f.number('duration_s', positive=True)
    base = load_scenario(scenario_file, overlays)
    # the campaign's box, else the scenario's, else 50 m: every run's scenario carries it, so
    # an exported run stops where the campaign's row did
    stop_box = f.number('stop_box_m', positive=True) if f.has('stop_box_m') else \
        base.stop_box_m or 50.0
    changes: dict[str, Any] = {'duration_s': duration, 'stop_box_m': stop_box}
    for key in ('initial_position_m', 'goal_m'):
        if f.has(key):
            changes[key] = f.vector(key, 3)
    base = replace(base, **changes)
    controllers = _controllers(f)
    estimators = _estimators(f)
    seeds = _seeds(f)
    recovery = _recovery(f, duration)
    parameters = _parameter_axes(f, base)
    spread = _spread(f, base.vehicle)
    raw_cases = f.raw('cases')
    if not isinstance(raw_cases, Mapping) or not raw_cases:
        raise ParamsError(source, f.key('cases'), 'expected a mapping of case names to damage')
    case_names = list(raw_cases)
    cases_f = f.sub('cases')
    runs: list[RunSpec] = []
    for case in case_names:
        _name(cases_f, cases_f.key(str(case)), case)
        axes = _case_axes(cases_f, case, base.vehicle, duration) + parameters
        fixed = {key: 0.0 for key in PARAM_KEYS}
        keys = [key for key, _ in axes]
        kinds = estimators or (base.estimator.kind,)
        total = len(runs) + math.prod(len(v) for _, v in axes) * len(controllers) * \
            len(kinds) * len(seeds)
        if total > MAX_RUNS:
            raise ParamsError(source, cases_f.key(case), f'{total} runs: more than {MAX_RUNS}')
        points = list(itertools.product(*(values for _, values in axes)))
        width = max(3, len(str(len(points) - 1)))
        for controller, kind in itertools.product(controllers, kinds):
            named = f'{controller}/{kind}' if estimators else controller
            for g, point in enumerate(points):
                params = {**fixed, **dict(zip(keys, point))}
                params = {key: float(params[key]) for key in PARAM_KEYS}
                grid = f'/g{g:0{width}d}' if len(points) > 1 else ''
                for seed in seeds:
                    params.update(_truth(base.vehicle, params, spread, seed))
                    runs.append(RunSpec(run_id=f'{case}/{named}{grid}/s{seed:03d}',
                                        index=len(runs), case=case, controller=controller,
                                        seed=seed, params=dict(params), estimator=kind))
    cases_f.finish()
    f.finish()
    root.finish()
    return Campaign(name=name, source=' + '.join([source, base.source]), runs=tuple(runs),
                    base=base, duration_s=duration, recovery=recovery,
                    cases=tuple(case_names), controllers=controllers, seeds=seeds,
                    spread=spread, estimators=estimators)


# --------------------------------------------------------------------------------------------
# one run as an ordinary scenario file


def _vehicle_mapping(v: VehicleParams) -> dict[str, Any]:
    out: dict[str, Any] = {
        'mass_quad_kg': v.mass_quad_kg, 'mass_payload_kg': v.mass_payload_kg,
        'cable_length_m': v.cable_length_m, 'gravity_m_s2': v.gravity_m_s2,
        'inertia_kg_m2': [float(x) for row in v.inertia_kg_m2 for x in row],
        'arm_length_m': v.arm_length_m, 'thrust_coeff': v.thrust_coeff,
        'torque_coeff': v.torque_coeff, 'motor_speed_min_rad_s': v.motor_speed_min_rad_s,
        'motor_speed_max_rad_s': v.motor_speed_max_rad_s}
    if v.propeller_radius_m is not None:
        out['propeller_radius_m'] = v.propeller_radius_m
    return out


def _gains_mapping(g: ControllerGains) -> dict[str, Any]:
    o = g.observer
    return {
        'kp': list(g.kp), 'kd': list(g.kd), 'vartheta': g.vartheta, 'k_r': g.k_r,
        'k_omega': g.k_omega, 'yaw_desired_rad': g.yaw_desired_rad,
        'omega_d_filter_s': g.omega_d_filter_s, 'rate_hz': g.rate_hz,
        'ftdo': {
            'c_alpha_chi': list(o.c_alpha_chi), 'c_beta_chi': list(o.c_beta_chi),
            'alpha_chi': o.alpha_chi, 'beta_chi': o.beta_chi,
            'eta_kappa_chi': list(o.eta_kappa_chi), 'c_alpha_omega': list(o.c_alpha_omega),
            'c_beta_omega': list(o.c_beta_omega), 'alpha_omega': o.alpha_omega,
            'beta_omega': o.beta_omega, 'eta_kappa_omega': list(o.eta_kappa_omega),
            'switching': str(o.switching.value), 'switching_gain': o.switching_gain}}


def _scenario_document(sc: Scenario, file_name: str) -> dict[str, Any]:
    m = sc.mocap
    mocap: dict[str, Any] = {
        'rate_hz': m.rate_hz, 'position_noise_std_m': m.position_noise_std_m,
        'orientation_noise_std_rad': m.orientation_noise_std_rad, 'latency_s': m.latency_s,
        'seed': m.seed, 'dropout_probability': m.dropout_probability}
    if m.dropouts_s:
        mocap['dropouts_s'] = [float(t) for window in m.dropouts_s for t in window]
    if m.payload_occlusions_s:
        mocap['payload_occlusions_s'] = [float(t) for w in m.payload_occlusions_s for t in w]
    # the estimator's keys (the cable and g are the vehicle's)
    est = {key: value for key, value in asdict(sc.estimator).items()
           if key not in ('cable_length_m', 'gravity_m_s2')}
    scenario = {
        'name': sc.name, 'vehicle_file': file_name, 'gains_file': file_name,
        'estimator_file': file_name, 'duration_s': sc.duration_s,
        'initial_position_m': list(sc.initial_position_m),
        'initial_yaw_rad': sc.initial_yaw_rad, 'goal_m': list(sc.goal_m),
        'damage': {'time_s': [e.time_s for e in sc.damage], 'rotor': [e.rotor for e in sc.damage],
                   'fraction': [e.fraction for e in sc.damage]},
        'mocap': mocap}
    if sc.attitude_loop is not None:
        loop = sc.attitude_loop
        scenario['attitude_loop'] = {
            'rate_hz': loop.rate_hz, 'tilt_max_deg': math.degrees(loop.tilt_max_rad),
            'thrust_model': 'hover' if loop.thrust_model == THRUST_HOVER else 'quadratic',
            'hover_throttle': loop.hover_throttle}
    scenario.update(effects_mapping(sc.effects))
    if sc.imu is not None:
        scenario['imu'] = asdict(sc.imu)
    if sc.true_vehicle is not None or sc.com_offset_m != (0.0, 0.0):
        t = sc.plant_vehicle
        scenario['true_vehicle'] = {
            'mass_quad_kg': t.mass_quad_kg, 'mass_payload_kg': t.mass_payload_kg,
            'cable_length_m': t.cable_length_m,
            'inertia_diag_kg_m2': [t.inertia_kg_m2[i][i] for i in range(3)],
            'thrust_coeff': t.thrust_coeff, 'torque_coeff': t.torque_coeff,
            'arm_length_m': t.arm_length_m, 'com_offset_m': list(sc.com_offset_m)}
    if sc.initial_payload_position_m is not None:
        scenario['initial_payload_position_m'] = list(sc.initial_payload_position_m)
    if sc.stop_box_m is not None:
        scenario['stop_box_m'] = sc.stop_box_m
    if sc.ground is not None:
        g = sc.ground
        scenario['ground'] = {
            'floor_z_m': g.floor_z_m, 'vehicle_contact_height_m': g.vehicle_contact_height_m,
            'crash_speed_m_s': g.crash_speed_m_s,
            'crash_tilt_deg': math.degrees(g.crash_tilt_rad),
            'payload_friction': g.payload_friction,
            'payload_lift_speed_m_s': g.payload_lift_speed_m_s}
    if sc.sortie is not None:
        plan = sc.sortie
        sortie: dict[str, Any] = {'mission_s': plan.mission_s,
                                  'rotor_damage': list(plan.rotor_damage)}
        if plan.takeoff_height_m is not None:
            sortie['takeoff_height_m'] = plan.takeoff_height_m
        if plan.damage_after_s is not None:
            sortie['damage_after_s'] = plan.damage_after_s
        if plan.flight:
            sortie['flight'] = dict(plan.flight)
        scenario['sortie'] = sortie
    # each node is given this file for what it reads (fts-bringup): the vehicle is every
    # node's, the scenario the plant's, the gains the controller's, the estimator settings the
    # estimator's; load_scenario reads them all
    return {'/**': {'ros__parameters': {'vehicle': _vehicle_mapping(sc.vehicle)}},
            '/fts/plant': {'ros__parameters': {'scenario': scenario}},
            '/fts/controller': {'ros__parameters': {'gains': _gains_mapping(sc.gains)}},
            '/fts/estimator': {'ros__parameters': {'estimator': est}}}


class _Dumper(yaml.SafeDumper):
    """Block mappings, lists on one line (as the shipped parameter files write them)."""


_Dumper.add_representer(list, lambda dumper, value: dumper.represent_sequence(
    'tag:yaml.org,2002:seq', value, flow_style=True))


def export_run(campaign: Campaign, run_id: str, path: str | Path) -> Path:
    """Write run ``run_id`` as one self-contained scenario file; returns its path.

    The file holds the scenario with its own ``vehicle``, ``gains`` and ``estimator``
    sections, and names itself as their files, so ``fts-sim FILE.yaml --controller C``
    flies exactly the run and ``fts-bringup --scenario FILE.yaml --controller C`` flies it
    live. The supervision settings are the shipped ``controller.yaml``'s (what fts-bringup
    gives the controller node); a campaign whose supervision differs cannot be exported.
    """
    run = campaign.run(run_id)
    scenario = campaign.scenario(run)
    path = Path(path)
    shipped = find_params_file('controller.yaml')
    if scenario.supervisor is not None and \
            controller_settings(shipped).supervisor != scenario.supervisor:
        raise ParamsError(campaign.source, 'controller_file', f'the campaign supervises its '
                          f'runs otherwise than {shipped}: a scenario file cannot carry that')
    doc = _scenario_document(scenario, path.name)
    values = ', '.join(f'{key} {run.params[key]!r}' for key in PARAM_KEYS)
    header = [f'Run {run.run_id} of campaign {campaign.name}, from {campaign.source}.',
              f'Values: {values}.', 'Fly it offline, or live:']
    lines = [line for text in header for line in textwrap.wrap(text, 97)]
    lines += [f'  fts-sim {path} --controller {run.controller}',
              f'  fts-bringup --scenario {path} --controller {run.controller}']
    text = ''.join(f'# {line}\n' for line in lines) + yaml.dump(
        doc, Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=99)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f'.{path.name}.tmp')
    tmp.write_text(text)
    os.replace(tmp, path)
    return path
