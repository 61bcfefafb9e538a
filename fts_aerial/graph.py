"""The graph a profile runs: its nodes, their parameter files and overrides, in start order.

``fts-bringup`` starts what :func:`plan_nodes` returns; ``fts-preflight`` plans the same graph
to know what to check, and :func:`check_node_parameters` builds each node's configuration from
it through the nodes' own strict loaders before anything starts.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

__all__ = ['PROFILES', 'DEFAULT_CLOCK', 'LOCKSTEP_NODES', 'NodeSpec', 'plan_nodes',
           'mavlink_urls', 'check_node_parameters',
           'station_spec']

#: the nodes the plant waits for in lockstep, when they are in the graph (the recorder too: a
#: lockstep flight's bag is complete)
LOCKSTEP_NODES = ('estimator', 'controller', 'mavlink_bridge', 'recorder')
#: the clock each profile runs on unless told (``fts-bringup --clock``)
DEFAULT_CLOCK = {'sim': 'sim', 'sitl': 'sim', 'field': 'wall'}
PROFILES = {'sim': ['recorder', 'plant', 'estimator', 'controller', 'viz'],
            'field': ['recorder', 'estimator', 'controller', 'viz'],
            'sitl': ['recorder', 'plant', 'estimator', 'controller', 'mavlink_bridge', 'viz']}


@dataclass
class NodeSpec:
    """One child process."""

    name: str
    module: str
    params_files: list[Path]
    overrides: dict[str, str] = field(default_factory=dict)
    #: the module's own arguments, before ``--ros-args`` (fts-station's options)
    argv: list[str] = field(default_factory=list)

    def command(self) -> list[str]:
        """The command line that starts it."""
        cmd = [sys.executable, '-u', '-m', self.module, *self.argv, '--ros-args']
        for f in self.params_files:
            cmd += ['--params-file', str(f)]
        for k, v in self.overrides.items():
            cmd += ['-p', f'{k}:={v}']
        return cmd


def plan_nodes(profile: str, scenario: Any, controller: str, bag: Path | None,
               extra_params: Sequence[Path], only: Sequence[str] | None,
               metadata: dict[str, Any], mavlink_url: str | None = None,
               plant_url: str | None = None, clock: str = 'wall', pace: float = 0.0,
               flight_duration_s: float = 0.0) -> list[NodeSpec]:
    """The nodes of a profile with their parameter files, in start order.

    ``clock`` ``sim`` (a profile with a simulated plant): the plant drives simulated time in
    lockstep (``clock: sim``, at most ``pace`` times real time, 0 as fast as the graph
    answers; the flight ends after ``flight_duration_s``), every other node runs with
    ``use_sim_time``; the estimator, the controller, the MAVLink bridge and the recorder
    answer each instant (:mod:`fts_aerial.core.lockstep`).
    """
    from fts_aerial.core.scenario import find_params_file
    vehicle, gains = Path(scenario.vehicle_file), Path(scenario.gains_file)
    scen = Path(scenario.path or scenario.source)
    est_file = Path(scenario.estimator_file) if scenario.estimator_file else \
        find_params_file('estimator.yaml')
    ctrl_file = find_params_file('controller.yaml')
    extra = list(extra_params)
    specs = {
        'plant': NodeSpec('plant', 'fts_aerial.nodes.plant', [vehicle, scen, *extra]),
        'estimator': NodeSpec('estimator', 'fts_aerial.nodes.estimator',
                              [vehicle, est_file, *extra]),
        'controller': NodeSpec('controller', 'fts_aerial.nodes.controller',
                               [vehicle, gains, ctrl_file, *extra],
                               {'controller_type': controller,
                                # the simulated plant waits frozen: take over with the goal,
                                # which bringup sends once discovery has settled
                                'goal_wait_s': '60.0' if profile in ('sim', 'sitl')
                                else '0.0'}),
        'mavlink_bridge': NodeSpec('mavlink_bridge', 'fts_aerial.nodes.mavlink_bridge',
                                   [vehicle, *extra], {'url': mavlink_url or ''}),
        # the viewer's topics, with the controller's geofence drawn
        'viz': NodeSpec('viz', 'fts_aerial.nodes.viz', [vehicle, *extra], _fence(scenario)),
        'recorder': NodeSpec('recorder', 'fts_aerial.nodes.recorder', [*extra], {
            'output': str(bag) if bag is not None else '/dev/null',
            'metadata_json': json.dumps(json.dumps(metadata))}),
    }
    names = list(PROFILES[profile])
    if mavlink_url and 'mavlink_bridge' not in names:
        names.append('mavlink_bridge')
    if 'mavlink_bridge' in names:
        specs['controller'].overrides['require_offboard_active'] = 'true'
    if profile == 'sitl':
        specs['plant'].overrides.update({'input': 'mavlink', 'mavlink.url': plant_url or ''})
    sortie = getattr(scenario, 'sortie', None)
    if sortie is not None:  # the flight phases fly it (docs/flight.md)
        ctrl = specs['controller'].overrides
        ctrl['flight.enabled'] = 'true'
        if sortie.takeoff_height_m is not None:
            ctrl['flight.takeoff_height_m'] = repr(float(sortie.takeoff_height_m))
        for key, value in sortie.flight:
            ctrl[f'flight.{key}'] = repr(float(value))
    if clock == 'sim':
        if 'plant' not in names:
            raise ValueError(f'--clock sim needs a simulated plant: the {profile} profile has '
                             'none (use --clock wall)')
        for name, spec in specs.items():
            if name != 'plant':
                spec.overrides['use_sim_time'] = 'true'
        waited = [f'/fts/{n}' for n in LOCKSTEP_NODES if n in names and (not only or n in only)
                  and (n != 'recorder' or bag is not None)]
        specs['plant'].overrides.update({
            'clock': 'sim', 'lockstep.nodes': json.dumps(waited),
            'lockstep.observers': json.dumps(['']),
            'lockstep.pace': repr(float(pace)),
            # a flight that starts on its goal rests as fts-sim's does, from the goal on
            'lockstep.rest_from_goal': 'true' if profile == 'sim' and sortie is None and
            'controller' in names else 'false',
            'flight_duration_s': repr(float(flight_duration_s))})
    if bag is None:
        names = [n for n in names if n != 'recorder']
    if only:
        unknown = [n for n in only if n not in specs]
        if unknown:
            raise SystemExit(f'fts-bringup: --only names unknown nodes: {", ".join(unknown)} '
                             f'(known: {", ".join(specs)})')
        names = [n for n in names if n in only]
    return [specs[n] for n in names]


def station_spec(scenario: Any, host: str, port: int, token: str | None,
                 sim_time: bool = False) -> NodeSpec:
    """fts-station for fts-bringup --station, with the scenario's geofence.

    ``sim_time``: its node follows the plant's /clock (the simulated clock).
    """
    argv = ['--host', host, '--port', str(port)]
    if token:
        argv += ['--token', token]
    fence = _fence(scenario)
    if fence:
        lo, hi = (json.loads(fence[k]) for k in ('fence_min_m', 'fence_max_m'))
        argv += ['--fence-min', *map(repr, lo), '--fence-max', *map(repr, hi)]
    return NodeSpec('station', 'fts_aerial.station.server', [], argv=argv,
                    overrides={'use_sim_time': 'true'} if sim_time else {})


def _fence(scenario: Any) -> dict[str, str]:
    """The viz node's overrides: the scenario's geofence (its controller file's), if known."""
    sup = getattr(scenario, 'supervisor', None)
    if sup is None:
        return {}
    return {'fence_min_m': repr([float(v) for v in sup.fence_min_m]),
            'fence_max_m': repr([float(v) for v in sup.fence_max_m])}


def mavlink_urls(profile: str, mavlink_url: str | None) -> tuple[str | None, str | None]:
    """(the bridge's URL, the emulated PX4's) for ``profile``.

    In ``sitl`` the plant listens on ``udpin:127.0.0.1:PORT``, PORT = 15000 + 2 (ROS_DOMAIN_ID
    mod 200), and the bridge sends there unless ``mavlink_url`` says otherwise.
    """
    if profile != 'sitl':
        return mavlink_url, None
    port = 15000 + int(os.environ.get('ROS_DOMAIN_ID', '0')) % 200 * 2
    return mavlink_url or f'udpout:127.0.0.1:{port}', f'udpin:127.0.0.1:{port}'


def check_node_parameters(specs: Sequence[NodeSpec]) -> None:
    """Build each node's configuration from its files and overrides as the node will.

    The same strict loaders as the nodes' own start-up (and ``fts-sim``): a missing, unknown,
    mistyped or out-of-range key raises :class:`ParamsError` naming the files and the key,
    before any process starts.
    """
    from fts_aerial.core.node_params import NodeParameters
    from fts_aerial.nodes.controller import controller_config
    from fts_aerial.nodes.estimator import estimator_config
    from fts_aerial.nodes.mavlink_bridge import bridge_config
    from fts_aerial.nodes.plant import plant_config
    from fts_aerial.nodes.viz import viz_config
    builders = {'plant': plant_config, 'estimator': estimator_config,
                'controller': controller_config, 'mavlink_bridge': bridge_config,
                'viz': viz_config}
    for spec in specs:
        build = builders.get(spec.name)
        if build is not None:
            build(NodeParameters.from_files(f'/fts/{spec.name}', spec.params_files,
                                            spec.overrides))
