"""One run's time series, from an offline log or from a bag, in one shape for metrics and plots."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fts_aerial.bag.errors import BagError
from fts_aerial.core.metrics import Crash, DamageMark, FlightSeries
from fts_aerial.core.timing import NS

__all__ = ['RunSeries', 'series_from_log', 'series_from_bag', 'damage_from_health',
           'marks_on_grid']


@dataclass
class RunSeries:
    """Time series of one run, all sampled at ``t_s`` (seconds from the first sample).

    Vectors are world frame except torques (body). ``None`` marks what the source lacks;
    ``crash`` the crash into the floor that ended the run (None: none).
    """

    scenario: str
    controller: str
    t_s: np.ndarray
    position_m: np.ndarray
    goal_m: np.ndarray
    swing_rad: np.ndarray
    thrust_n: np.ndarray | None = None
    torque_nm: np.ndarray | None = None
    force_hat_n: np.ndarray | None = None
    force_true_n: np.ndarray | None = None
    torque_hat_nm: np.ndarray | None = None
    torque_true_nm: np.ndarray | None = None
    motor_speeds_rad_s: np.ndarray | None = None
    damage: list[DamageMark] = field(default_factory=list)
    wall_time_s: float | None = None
    start_ns: int = 0
    crash: Crash | None = None

    def flight(self) -> FlightSeries:
        """The subset the metrics need."""
        return FlightSeries(t_s=self.t_s, position_m=self.position_m, goal_m=self.goal_m,
                            swing_rad=self.swing_rad, motor_speeds_rad_s=self.motor_speeds_rad_s,
                            force_hat_n=self.force_hat_n, force_true_n=self.force_true_n,
                            torque_hat_nm=self.torque_hat_nm, torque_true_nm=self.torque_true_nm,
                            damage=list(self.damage), crash=self.crash)


def series_from_log(log: Any, damage: list[DamageMark]) -> RunSeries:
    """From a :class:`fts_aerial.sim.runner.SimLog` (its stamps count from the scenario's t = 0).

    The damage times go through the same int nanoseconds as the samples' stamps, so an event
    and the sample at its instant compare equal.
    """
    a = log.arrays()
    return RunSeries(
        scenario=log.scenario, controller=log.controller,
        t_s=a['stamp_ns'] * 1e-9, position_m=a['position_m'], goal_m=a['goal_m'],
        swing_rad=a['swing_rad'], thrust_n=a['thrust_n'], torque_nm=a['torque_nm'],
        force_hat_n=a['force_hat_n'], force_true_n=a['force_true_n'],
        torque_hat_nm=a['torque_hat_nm'], torque_true_nm=a['torque_true_nm'],
        motor_speeds_rad_s=a['motor_speeds_rad_s'],
        damage=marks_on_grid(damage), wall_time_s=log.wall_time_s, start_ns=0,
        crash=log.crash)


def marks_on_grid(damage: list[DamageMark]) -> list[DamageMark]:
    """The damage marks at their instants on the simulation's int-nanosecond grid.

    So that an event and the sample at its instant compare equal.
    """
    return [DamageMark(round(d.time_s * NS) * 1e-9, d.rotor, d.fraction) for d in damage]


def damage_from_health(stamps_ns: np.ndarray, zeta_f: np.ndarray, t0_ns: int
                       ) -> list[DamageMark]:
    """Damage events from a /sim/rotor_health series (zeta_f per rotor).

    The rotors are healthy before the first sample; one mark per rotor whose coefficient changed.
    """
    marks = []
    prev = np.ones(4)
    for stamp, z in zip(stamps_ns, zeta_f):
        for rotor in range(4):
            if abs(z[rotor] - prev[rotor]) > 1e-12:
                fraction = 1.0 - max(0.0, float(z[rotor])) ** (1.0 / 3.0)
                marks.append(DamageMark((int(stamp) - t0_ns) * 1e-9, rotor + 1,
                                        round(fraction, 12)))
        prev = np.asarray(z, dtype=float)
    return marks


def _hold(base_ns: np.ndarray, stamps_ns: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Sample ``values`` at the base times by zero-order hold.

    The last sample at or before each base time is taken; the first one before the series starts.
    """
    order = np.argsort(stamps_ns, kind='stable')
    stamps_ns, values = stamps_ns[order], values[order]
    idx = np.searchsorted(stamps_ns, base_ns, side='right') - 1
    return values[np.clip(idx, 0, len(values) - 1)]


def _crash_from_diagnostics(values: dict[str, str]) -> Crash | None:
    """The crash the simulated plant's /diagnostics report (its values), or None."""
    try:
        return Crash(float(values['crash_time_s']), float(values['impact_speed_m_s']),
                     float(values['impact_vertical_speed_m_s']))
    except (KeyError, ValueError):
        return None


def series_from_bag(path: str | Path) -> RunSeries:
    """Rebuild a run from a bag (truth topics when the plant was simulated, else estimates).

    A crash into the floor from the bag's metadata (fts-sim), else from the simulated plant's
    last /diagnostics (``crash_time_s`` from take-off and the impact speeds).
    """
    from fts_aerial.bag.reader import BagReader
    from msg_adapters.ros import (float_array_from_msg, goal_from_msg, odom_from_msg,
                                  swing_from_msg, time_to_ns, vector3_from_msg)

    wanted = ['/sim/truth/odom', '/fts/state/odom', '/sim/truth/swing', '/fts/state/swing',
              '/fts/goal', '/fts/cmd', '/fts/disturbance/force', '/fts/disturbance/torque',
              '/sim/truth/disturbance/force', '/sim/truth/disturbance/torque',
              '/sim/rotor_health', '/sim/motor_speeds']
    data: dict[str, list[tuple[int, Any]]] = {name: [] for name in wanted}
    frame_stamp: int | None = None  # stamp of the plant's latest frame, in log order
    crash: Crash | None = None
    with BagReader(path) as bag:
        meta = bag.metadata('fts_aerial') or {}
        present = set(bag.topics())
        for m in bag.messages([w for w in [*wanted, '/diagnostics'] if w in present]):
            msg = m.message
            if m.topic == '/diagnostics':
                for st in msg.status:
                    if st.name == '/fts/plant':
                        crash = _crash_from_diagnostics({kv.key: kv.value for kv in st.values})
            elif m.topic.endswith('/odom'):
                stamp, state = odom_from_msg(msg)
                data[m.topic].append((stamp, state.position))
                if m.topic == '/sim/truth/odom':
                    frame_stamp = stamp
            elif m.topic.endswith('/swing'):
                stamp, swing, _ = swing_from_msg(msg)
                data[m.topic].append((stamp, swing))
            elif m.topic == '/fts/goal':
                stamp, goal, _ = goal_from_msg(msg)
                data[m.topic].append((m.log_time_ns, goal))
            elif m.topic == '/fts/cmd':
                wr = msg.wrench[0]
                data[m.topic].append((time_to_ns(msg.header.stamp),
                                      np.array([wr.force.z, wr.torque.x, wr.torque.y,
                                                wr.torque.z])))
            elif '/disturbance/' in m.topic:
                stamp, vec, _ = vector3_from_msg(msg)
                data[m.topic].append((stamp, vec))
            else:
                # Float64MultiArray carries no stamp. The plant publishes it right after the
                # frame's /sim/truth/odom, so it takes that frame's stamp (its receive time
                # would put a damage event a few ms late, after the frame that shows it);
                # without truth odometry the log time stands in
                stamp = frame_stamp if frame_stamp is not None else int(m.log_time_ns)
                data[m.topic].append((stamp, float_array_from_msg(msg)))
    truth = bool(data['/sim/truth/odom'])
    odom = data['/sim/truth/odom' if truth else '/fts/state/odom']
    swing = data['/sim/truth/swing' if data['/sim/truth/swing'] else '/fts/state/swing']
    if len(odom) < 2:
        raise BagError(str(path), 'bag holds fewer than two odometry messages '
                       '(/sim/truth/odom or /fts/state/odom)')
    if not swing:
        raise BagError(str(path), 'bag holds no swing angles (/sim/truth/swing or '
                       '/fts/state/swing)')
    if not data['/fts/goal']:
        raise BagError(str(path), 'bag holds no goal (/fts/goal)')
    base = np.array([s for s, _ in odom], dtype=np.int64)
    # t = 0: the flight's start when the bag says it (fts-sim), else the first state
    t0 = int(meta['start_ns']) if isinstance(meta.get('start_ns'), int) else int(base[0])

    def series(name: str) -> np.ndarray | None:
        rows = data[name]
        if not rows:
            return None
        return _hold(base, np.array([s for s, _ in rows], dtype=np.int64),
                     np.array([v for _, v in rows]))

    cmd = series('/fts/cmd')
    health = data['/sim/rotor_health']
    damage = damage_from_health(np.array([s for s, _ in health], dtype=np.int64),
                                np.array([v for _, v in health]), t0) if health else []
    if isinstance(meta.get('damage'), list):
        # the plant's own record of its events (bag clock, ns) is exact; rotor_health carries
        # no stamp of its own
        damage = [DamageMark((int(d['stamp_ns']) - t0) * 1e-9, int(d['rotor']),
                             float(d['fraction'])) for d in meta['damage']]
    wall = meta.get('wall_time_s')
    told = meta.get('crash')
    if isinstance(told, dict):  # fts-sim's own record
        crash = Crash(float(told['time_s']), float(told['speed_m_s']),
                      float(told['vertical_speed_m_s']))
    return RunSeries(
        scenario=str(meta.get('scenario', Path(path).stem)),
        controller=str(meta.get('controller', 'unknown')),
        t_s=(base - t0) * 1e-9, position_m=np.array([v for _, v in odom]),
        goal_m=series('/fts/goal'), swing_rad=series('/sim/truth/swing' if
                                                     data['/sim/truth/swing'] else
                                                     '/fts/state/swing'),
        thrust_n=None if cmd is None else cmd[:, 0],
        torque_nm=None if cmd is None else cmd[:, 1:],
        force_hat_n=series('/fts/disturbance/force'),
        force_true_n=series('/sim/truth/disturbance/force'),
        torque_hat_nm=series('/fts/disturbance/torque'),
        torque_true_nm=series('/sim/truth/disturbance/torque'),
        motor_speeds_rad_s=series('/sim/motor_speeds'), damage=damage,
        wall_time_s=float(wall) if isinstance(wall, (int, float)) and math.isfinite(wall)
        else None, start_ns=t0, crash=crash)
