"""Scenarios, loaded from ROS 2 parameter files (see ``params/*.yaml``).

A scenario names the vehicle, gains, estimator and controller files, the initial state, the
goal, the duration, blade-damage events and the mocap model (noise, latency, dropouts,
occlusions, random frame loss). The world part (initial state, damage, mocap) is read by
:func:`world_from_fields` for ``fts-sim`` and for the live plant node alike, so a scenario file
means the same thing to both.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from fts_aerial.core.autopilot import (AttitudeLoop, LinkModel, attitude_loop_from_fields,
                                       link_from_fields)
from fts_aerial.core.damage import Mixer
from fts_aerial.core.effects import RotorWorld, WorldEffects, effects_from_fields
from fts_aerial.core.estimator import EstimatorParams, estimator_params_from_mapping
from fts_aerial.core.flight import (FlightParams, SortiePlan, flight_params_from_fields,
                                    sortie_from_fields)
from fts_aerial.core.params import (ControllerGains, ParamsError, VehicleParams, deep_merge,
                                    Fields, gains_from_mapping, load_ros_parameters,
                                    vehicle_from_mapping)
from fts_aerial.core.plant import GroundParams, Plant, PlantState
from fts_aerial.core.so3 import rot_z
from fts_aerial.core.supervisor import (ControllerSettings, SupervisorParams,
                                        controller_settings_from_mapping)
from fts_aerial.core.world import (DamageEvent, ImuModel, MocapModel, damage_events_from_fields,
                                   ground_params_from_fields, imu_model_from_fields,
                                   mocap_model_from_fields)

__all__ = ['DamageEvent', 'MocapModel', 'Scenario', 'SortiePlan', 'WorldSpec', 'load_scenario',
           'find_params_file', 'params_dirs', 'world_from_fields', 'controller_settings',
           'true_vehicle_from_fields', 'TRUE_VEHICLE_KEYS']


@dataclass(frozen=True)
class Scenario:
    """Everything one simulated flight needs.

    ``attitude_loop``: fly the commands through the autopilot model of
    :class:`~fts_aerial.core.autopilot.AttitudeLoop` (as the MAVLink chain does) instead of
    applying their torque directly. ``ground``: the floor, every world's (a scenario without
    a ``ground`` mapping has the default one, z = 0; None, only in code: free space);
    ``initial_payload_position_m``: where the payload starts, the cable slack (None: hanging
    straight below the vehicle, taut). ``stop_box_m``: the flight ends, diverged, once the
    vehicle is farther than this from its start along an axis [m] (None: never; a campaign's
    runs carry its ``stop_box_m``). ``sortie``: a whole sortie from the floor, flown with
    the flight phases ``flight`` (the controller file's ``flight:`` section, enabled, with the
    sortie's keys over it), as fts-bringup gives them to the controller node.
    """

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
    supervisor: SupervisorParams | None = None
    controller_file: str | None = None
    attitude_loop: AttitudeLoop | None = None
    ground: GroundParams | None = GroundParams()
    initial_payload_position_m: tuple[float, float, float] | None = None
    stop_box_m: float | None = None
    sortie: SortiePlan | None = None
    flight: FlightParams | None = None
    #: the scenario's own file (``source`` also names the overlays)
    path: str = ''
    #: the world's effects beyond (1)-(8) (:mod:`fts_aerial.core.effects`; default: none)
    effects: WorldEffects = WorldEffects()
    #: the flight controller's gyro (None: exact)
    imu: ImuModel | None = None
    #: the vehicle as it is, when it differs from ``vehicle`` (the controller's model): a
    #: campaign's vehicle spread; and its centre of mass's offset (x, y) [m] body
    true_vehicle: VehicleParams | None = None
    com_offset_m: tuple[float, float] = (0.0, 0.0)
    #: the rate of the vehicle's IMU stream, /fts/imu [Hz] (None: with each mocap frame)
    imu_rate_hz: float | None = None
    #: the transport from the controller to the vehicle offline (live: the real one)
    link: LinkModel = LinkModel()

    @property
    def plant_vehicle(self) -> VehicleParams:
        """The vehicle the plant flies (``true_vehicle``, else ``vehicle``)."""
        return self.true_vehicle if self.true_vehicle is not None else self.vehicle

    @property
    def world(self) -> 'WorldSpec':
        """The world part: what the plant flies through."""
        return WorldSpec(self.initial_position_m, self.initial_yaw_rad, self.damage, self.mocap,
                         self.ground, self.initial_payload_position_m, self.stop_box_m,
                         self.effects, self.imu, self.true_vehicle, self.com_offset_m,
                         self.imu_rate_hz)

    def with_duration(self, duration_s: float) -> 'Scenario':
        """Same scenario, another duration."""
        from dataclasses import replace
        return replace(self, duration_s=float(duration_s))


@dataclass(frozen=True)
class WorldSpec:
    """The scenario's world: initial position (world, m) and yaw [rad], damage, mocap, floor.

    ``ground``: the floor (the default one, z = 0; None, only in code: free space);
    ``initial_payload_position_m`` None: the payload hangs
    straight below the vehicle on the taut cable. ``stop_box_m``: the simulated flight ends,
    diverged, once the vehicle is farther than this from its start along an axis, or its state
    is not finite (:func:`~fts_aerial.core.world.left_box`; None: never).
    """

    initial_position_m: tuple[float, float, float]
    initial_yaw_rad: float
    damage: tuple[DamageEvent, ...]
    mocap: MocapModel
    ground: GroundParams | None = GroundParams()
    initial_payload_position_m: tuple[float, float, float] | None = None
    stop_box_m: float | None = None
    effects: WorldEffects = WorldEffects()
    imu: ImuModel | None = None
    true_vehicle: VehicleParams | None = None
    com_offset_m: tuple[float, float] = (0.0, 0.0)
    #: the rate of the vehicle's IMU stream [Hz] (None: one report with each mocap frame)
    imu_rate_hz: float | None = None

    def dynamics(self, vehicle: VehicleParams) -> RotorWorld:
        """The plant at this world's initial state in its effects, driven by rotor speeds.

        ``vehicle``: the vehicle file's; the plant flies this world's ``true_vehicle`` when it
        has one. The turbulence draws from the world's seed (``mocap.seed``), a stream of its
        own.
        """
        truth = self.true_vehicle if self.true_vehicle is not None else vehicle
        return RotorWorld(self.plant(truth), self.effects, self.mocap.seed)

    def mixer(self, vehicle: VehicleParams) -> Mixer:
        """The rotors: the nominal inverse of ``vehicle``, the actual rows of the truth."""
        return Mixer(vehicle, self.true_vehicle, self.com_offset_m)

    def plant(self, vehicle: VehicleParams) -> Plant:
        """The plant at this world's initial state (at rest).

        Raises:
            ValueError: the initial state is not possible (payload beyond the cable, vehicle
                or payload below the floor).
        """
        return Plant(vehicle, PlantState(position=np.array(self.initial_position_m, dtype=float),
                                         rotation=rot_z(self.initial_yaw_rad)),
                     ground=self.ground, payload_position_m=self.initial_payload_position_m)


#: keys of the ``scenario`` mapping that name the flight rather than the world
FLIGHT_KEYS = ('name', 'vehicle_file', 'gains_file', 'estimator_file', 'controller_file',
               'duration_s', 'goal_m', 'attitude_loop', 'sortie', 'link')


def world_from_fields(f: Fields, vehicle: VehicleParams | None = None) -> WorldSpec:
    """The world keys of a ``scenario`` mapping (strict): initial state, damage, mocap, effects.

    ``mocap`` may be left out (a perfect 100 Hz mocap, seed 0), as may ``ground`` (the floor
    every world has: without the key the default :class:`~fts_aerial.core.plant.GroundParams`,
    z = 0), ``initial_payload_position_m``, ``stop_box_m``, ``imu``, ``imu_rate_hz`` and each
    effect of :data:`~fts_aerial.core.effects.WORLD_EFFECT_KEYS`; the plant node and ``fts-sim``
    both read a scenario through this (``vehicle``: for the ground effect's default rotor
    radius).
    """
    mocap = mocap_model_from_fields(f.sub('mocap')) if f.has('mocap') else MocapModel()
    ground = ground_params_from_fields(f.sub('ground')) if f.has('ground') else GroundParams()
    payload = f.vector('initial_payload_position_m', 3) if f.has('initial_payload_position_m') \
        else None
    box = f.number('stop_box_m', positive=True) if f.has('stop_box_m') else None
    truth, com = (None, (0.0, 0.0)) if vehicle is None or not f.has('true_vehicle') else \
        true_vehicle_from_fields(f.sub('true_vehicle'), vehicle)
    return WorldSpec(
        initial_position_m=f.vector('initial_position_m', 3),  # type: ignore[arg-type]
        initial_yaw_rad=f.number('initial_yaw_rad'),
        damage=damage_events_from_fields(f.sub('damage')), mocap=mocap, ground=ground,
        initial_payload_position_m=payload, stop_box_m=box,  # type: ignore[arg-type]
        effects=effects_from_fields(f, None if vehicle is None else vehicle.propeller_radius_m,
                                    ground),
        imu=imu_model_from_fields(f.sub('imu')) if f.has('imu') else None,
        true_vehicle=truth, com_offset_m=com,
        imu_rate_hz=f.number('imu_rate_hz', minimum=10.0, maximum=1000.0)
        if f.has('imu_rate_hz') else None)


#: the keys of ``scenario.true_vehicle``, each optional: the vehicle as it is where it differs
#: from the vehicle file (the controller's model), e.g. one draw of a campaign's vehicle spread
TRUE_VEHICLE_KEYS = ('mass_quad_kg', 'mass_payload_kg', 'cable_length_m',
                     'inertia_diag_kg_m2', 'thrust_coeff', 'torque_coeff', 'arm_length_m',
                     'com_offset_m')


def true_vehicle_from_fields(f: Fields, vehicle: VehicleParams
                             ) -> tuple[VehicleParams, tuple[float, float]]:
    """``scenario.true_vehicle`` over ``vehicle``: (the plant's vehicle, centre of mass (x, y)).

    Every key of :data:`TRUE_VEHICLE_KEYS` is optional (the vehicle file's value);
    ``inertia_diag_kg_m2`` replaces the inertia by that diagonal; ``com_offset_m`` [x, y] (body
    FLU, m) moves the centre of mass away from the rotors' centre.
    """
    from dataclasses import replace
    changes: dict[str, Any] = {}
    for key in ('mass_quad_kg', 'mass_payload_kg', 'cable_length_m', 'thrust_coeff',
                'torque_coeff', 'arm_length_m'):
        if f.has(key):
            changes[key] = f.number(key, positive=True)
    if f.has('inertia_diag_kg_m2'):
        d = f.vector('inertia_diag_kg_m2', 3, positive=True)
        changes['inertia_kg_m2'] = ((d[0], 0.0, 0.0), (0.0, d[1], 0.0), (0.0, 0.0, d[2]))
    com = f.vector('com_offset_m', 2) if f.has('com_offset_m') else (0.0, 0.0)
    if max(abs(com[0]), abs(com[1])) > 0.5 * (changes.get('arm_length_m') or vehicle.arm_length_m):
        raise ParamsError(f.source, f.key('com_offset_m'),
                          f'{list(com)} m: the centre of mass would sit beside the rotors')
    f.finish()
    truth = replace(vehicle, **changes)
    if truth.max_thrust_n <= truth.hover_thrust_n:
        raise ParamsError(f.source, f.key('').rstrip('.'), 'the true vehicle cannot hover: '
                          f'{truth.max_thrust_n:.2f} N at full speed')
    return truth, (float(com[0]), float(com[1]))


def _controller_mapping(path: Path, overlays: Sequence[str | Path]) -> dict[str, Any]:
    """The controller node's parameters in ``path`` with the overlays' controller sections."""
    out = load_ros_parameters(path, '/fts/controller')
    for file in overlays:
        try:
            deep_merge(out, load_ros_parameters(file, '/fts/controller'))
        except ParamsError as exc:
            if exc.key != '<file>' or 'no section applies' not in exc.why:
                raise
    return out


def controller_settings(path: str | Path, overlays: Sequence[str | Path] = ()
                        ) -> 'ControllerSettings':
    """The controller node's settings from ``path`` (and overlays), as the node reads them."""
    from fts_aerial.core.controllers import CONTROLLERS
    source = ' + '.join(map(str, [path, *overlays]))
    return controller_settings_from_mapping(_controller_mapping(Path(path), overlays), source,
                                            controllers=tuple(CONTROLLERS))


def _sortie_flight(controller_file: Path, overlays: Sequence[str | Path], sortie: SortiePlan,
                   cable_length_m: float) -> FlightParams:
    """The flight phases of a sortie: the controller's ``flight:`` with the sortie's keys."""
    mapping = dict(_controller_mapping(Path(controller_file), overlays).get('flight', {}))
    mapping['enabled'] = True
    if sortie.takeoff_height_m is not None:
        mapping['takeoff_height_m'] = sortie.takeoff_height_m
    mapping.update(sortie.flight)
    return flight_params_from_fields(Fields(mapping, f'{controller_file} + scenario.sortie',
                                            'flight.'), cable_length_m=cable_length_m)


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
            deep_merge(out, params[key])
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
    root = Fields(params, source, '')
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
                                              str(estimator_file or 'estimator defaults'),
                                              vehicle.gravity_m_s2)
    duration = f.number('duration_s', positive=True)
    world = world_from_fields(f, vehicle)
    controller_file = path.parent / f.string('controller_file') if f.has('controller_file') \
        else find_params_file('controller.yaml')
    settings = controller_settings(controller_file, overlays)
    loop = attitude_loop_from_fields(f.sub('attitude_loop')) if f.has('attitude_loop') else None
    link = link_from_fields(f.sub('link')) if f.has('link') else LinkModel()
    sortie = sortie_from_fields(f.sub('sortie')) if f.has('sortie') else None
    scenario = Scenario(
        name=f.string('name'), source=source, vehicle=vehicle, gains=gains, duration_s=duration,
        initial_position_m=world.initial_position_m, initial_yaw_rad=world.initial_yaw_rad,
        goal_m=f.vector('goal_m', 3),  # type: ignore[arg-type]
        damage=world.damage, mocap=world.mocap,
        vehicle_file=str(vehicle_file), gains_file=str(gains_file), estimator=estimator,
        estimator_file=None if estimator_file is None else str(estimator_file),
        supervisor=settings.supervisor, controller_file=str(controller_file), attitude_loop=loop,
        ground=world.ground, initial_payload_position_m=world.initial_payload_position_m,
        stop_box_m=world.stop_box_m, sortie=sortie,
        flight=None if sortie is None else _sortie_flight(controller_file, overlays, sortie,
                                                          vehicle.cable_length_m),
        path=str(path), effects=world.effects, imu=world.imu, true_vehicle=world.true_vehicle,
        com_offset_m=world.com_offset_m, link=link, imu_rate_hz=world.imu_rate_hz)
    try:
        world.plant(vehicle)
    except ValueError as exc:
        raise ParamsError(source, 'scenario', f'initial state: {exc}') from None
    f.finish()
    for key in ('vehicle', 'gains', 'estimator'):  # a self-contained file holds its own
        if root.has(key):
            root.raw(key)
    root.finish()
    return scenario
