"""A sortie from the floor, read back from its bag: phases, landing, payload on the floor.

The figures of a ``ground_sortie``-like flight (fts-bringup prints them and writes
``DIR/sortie.json``; ``test/test_ground_sortie.py`` asserts on them), from the simulated
plant's truth: /sim/truth/odom (the vehicle), /sim/truth/swing with its cable joints (the
payload is gamma + |d| p(Theta), :func:`fts_aerial.core.flight.payload_position`), the phases on
/fts/flight/phase, the commands, the plant's /diagnostics (its cable and vehicle modes, armed)
and /sim/rotor_health (the damage).

- ``payload_floor_speed_max_m_s``: the largest horizontal speed of the payload between two
  truth samples with it on the floor (z within 2 mm of it): a dragged payload shows here.
- ``vehicle_payload_gap_min_m``: the smallest height of the vehicle's gear (CoM minus its
  contact height) above the payload while the payload is within the vehicle's radius (arm plus
  propeller) horizontally; negative: the vehicle hit it. None: never that close.
- ``touchdown_offset_m``: the horizontal distance between vehicle and payload at the end.
- ``max_swing_mission_deg``: the largest truth swing in the mission phase, cable taut.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from fts_aerial.bag.errors import BagError
from fts_aerial.core.flight import payload_position
from fts_aerial.core.timing import NS

__all__ = ['sortie_from_bag', 'sortie_from_log', 'sortie_figures', 'sortie_table', 'plot_sortie',
           'FLOOR_BAND_M']

PHASE_COLOURS = {'idle': '0.9', 'takeoff': 'tab:blue', 'mission': 'tab:green',
                 'landing': 'tab:orange', 'landed': '0.8', 'abort': 'tab:red'}

#: a payload this close above the floor is on it [m]
FLOOR_BAND_M = 0.002


def _diag_values(msg: Any, name: str) -> dict[str, str] | None:
    for st in msg.status:
        if st.name == name:
            return {kv.key: kv.value for kv in st.values}
    return None


def sortie_from_bag(path: str | Path, vehicle: Any, ground: Any | None, *,
                    plot_to: str | Path | None = None) -> dict[str, Any]:
    """The sortie's figures (module docstring) from the bag at ``path``.

    ``vehicle``: :class:`~fts_aerial.core.params.VehicleParams`; ``ground``:
    :class:`~fts_aerial.core.plant.GroundParams` (None: floor at 0, gear 0.1 m); with
    ``plot_to`` also :func:`plot_sortie`'s figure there.

    Raises:
        BagError: the bag lacks the phases or the plant's truth.
    """
    from fts_aerial.bag.reader import BagReader
    from msg_adapters.ros import float_array_from_msg, odom_from_msg, swing_cable_from_msg

    path = str(path)
    phases: list[tuple[int, str]] = []
    odom: dict[int, np.ndarray] = {}
    swing: dict[int, tuple[tuple[float, float], tuple[float, float] | None]] = {}
    thrust: list[float] = []
    plant_diag: dict[str, str] = {}
    vehicle_modes: set[str] = set()
    damage_ns: int | None = None
    offboard: bool | None = None  # the bridge's last word: armed and in OFFBOARD
    with BagReader(path) as bag:
        present = set(bag.topics())
        need = ['/fts/flight/phase', '/sim/truth/odom', '/sim/truth/swing']
        missing = [t for t in need if t not in present]
        if missing:
            raise BagError(path, f'bag lacks {", ".join(missing)} (a sortie needs the flight '
                           'phases and the simulated plant\'s truth)')
        topics = need + [t for t in ('/fts/cmd', '/diagnostics', '/sim/rotor_health',
                                     '/fts/vehicle/offboard_active') if t in present]
        for m in bag.messages(topics):
            msg = m.message
            if m.topic == '/fts/flight/phase':
                phases.append((m.log_time_ns, str(msg.data)))
            elif m.topic == '/sim/truth/odom':
                stamp, st = odom_from_msg(msg)
                odom[stamp] = st.position
            elif m.topic == '/sim/truth/swing':
                stamp, theta, _, cable = swing_cable_from_msg(msg)
                swing[stamp] = (theta, cable)
            elif m.topic == '/fts/vehicle/offboard_active':
                offboard = bool(msg.data)
            elif m.topic == '/fts/cmd':
                thrust.append(float(msg.wrench[0].force.z))
            elif m.topic == '/diagnostics':
                values = _diag_values(msg, '/fts/plant')
                if values is not None:
                    plant_diag = values
                    vehicle_modes.add(values.get('vehicle', ''))
            elif m.topic == '/sim/rotor_health' and damage_ns is None:
                zeta = float_array_from_msg(msg)
                if np.any(np.asarray(zeta) < 1.0 - 1e-9):
                    damage_ns = m.log_time_ns
    if not phases:
        raise BagError(path, 'no flight phase recorded on /fts/flight/phase')
    stamps = sorted(set(odom) & set(swing))
    if not stamps:
        raise BagError(path, 'no truth sample with both the vehicle and the swing')
    gamma = np.array([odom[s] for s in stamps])
    theta = np.array([swing[s][0] for s in stamps])
    length = np.array([vehicle.cable_length_m if swing[s][1] is None else swing[s][1][0]
                       for s in stamps])
    payload = np.array([payload_position(g, th, d) for g, th, d in zip(gamma, theta, length)])
    # armed: the bridge's last report, else the emulated PX4's diagnostics (None: no PX4)
    armed: bool | None = offboard if offboard is not None else \
        (None if 'armed' not in plant_diag else plant_diag['armed'] == 'True')
    return sortie_figures(
        np.array(stamps, dtype=np.int64), gamma, payload, theta, phases, vehicle, ground,
        vehicle_mode=plant_diag.get('vehicle'), crashed='crashed' in vehicle_modes,
        armed=armed, thrust_final_n=thrust[-1] if thrust else None, damage_ns=damage_ns,
        plot_to=plot_to)


def sortie_from_log(log: Any, scenario: Any, *, plot_to: str | Path | None = None
                    ) -> dict[str, Any]:
    """The same figures from an offline run (:class:`~fts_aerial.sim.runner.SimLog`)."""
    if not log.phases:
        raise ValueError(f'{scenario.name}: the run flew no flight phases (no sortie)')
    a = log.arrays()
    damage = [t for t, _, text in log.events if text.startswith('sortie: rotor damage')]
    vehicle_mode = 'crashed' if log.crashed else \
        ('landed' if a['position_m'].size and a['position_m'][-1, 2] <=
         (0.0 if scenario.ground is None else scenario.ground.floor_z_m
          + scenario.ground.vehicle_contact_height_m) + 1e-9 else 'airborne')
    thrust = a['thrust_n']
    return sortie_figures(a['stamp_ns'], a['position_m'], a['payload_position_m'],
                          a['swing_rad'], log.phases, scenario.vehicle, scenario.ground,
                          vehicle_mode=vehicle_mode, crashed=log.crashed, armed=None,
                          thrust_final_n=float(thrust[-1]) if thrust.size else None,
                          damage_ns=damage[0] if damage else None, plot_to=plot_to)


def sortie_figures(stamps_ns: np.ndarray, vehicle_m: np.ndarray, payload_m: np.ndarray,
                   swing_rad: np.ndarray, phases: list[tuple[int, str]], vehicle: Any,
                   ground: Any | None, *, vehicle_mode: str | None, crashed: bool,
                   armed: bool | None, thrust_final_n: float | None, damage_ns: int | None,
                   plot_to: str | Path | None = None) -> dict[str, Any]:
    """The figures of the module docstring from the truth at ``stamps_ns`` [ns].

    ``vehicle_m``, ``payload_m`` (n, 3) world [m]; ``swing_rad`` (n, 2), the direction of a
    slack cable; ``phases`` (time [ns], phase) as they began; ``vehicle_mode`` the plant's last
    (landed, ...); ``armed`` the vehicle's last word (None: no flight controller, then a cut
    thrust is the disarm); ``damage_ns`` when the blades were cut.
    """
    floor = 0.0 if ground is None else ground.floor_z_m
    contact = 0.1 if ground is None else ground.vehicle_contact_height_m
    radius = vehicle.arm_length_m + (vehicle.propeller_radius_m or 0.127)
    gamma, payload, theta = vehicle_m, payload_m, swing_rad
    t0 = min(phases[0][0], int(stamps_ns[0]))
    t_s = (stamps_ns - t0) / NS
    length = np.linalg.norm(payload - gamma, axis=1)
    on_floor = payload[:, 2] <= floor + FLOOR_BAND_M
    both = on_floor[1:] & on_floor[:-1]
    dt = np.diff(t_s)
    step = np.hypot(*(np.diff(payload[:, :2], axis=0).T))
    moving = both & (dt > 0)
    speeds = step[moving] / dt[moving]
    horizontal = np.hypot(*(gamma[:, :2] - payload[:, :2]).T)
    near = horizontal < radius
    gaps = gamma[near, 2] - contact - payload[near, 2]
    # the mission phase's windows (to the next phase change)
    mission = [(t, nxt) for (t, ph), (nxt, _) in zip(phases, phases[1:] + [(2 ** 62, '')])
               if ph == 'mission']
    in_mission = np.zeros(len(stamps_ns), bool)
    for start, end in mission:
        in_mission |= (stamps_ns >= start) & (stamps_ns < end)
    sel = in_mission & (length >= vehicle.cable_length_m - 0.02)
    final_phase = phases[-1][1]
    mission_start = mission[0][0] if mission else None
    if plot_to is not None:
        plot_sortie(plot_to, t_s, gamma, payload, [((t - t0) / NS, ph) for t, ph in phases],
                    on_floor, floor + contact)
    return {
        'phases': [{'phase': ph, 't_s': round((t - t0) / NS, 2)} for t, ph in phases],
        'final_phase': final_phase,
        'plant_vehicle': vehicle_mode,
        'crashed': crashed,
        'armed_final': armed,
        'thrust_final_n': thrust_final_n,
        'landed': final_phase == 'landed' and vehicle_mode == 'landed',
        'disarmed': armed is False or (armed is None and thrust_final_n == 0.0),
        'payload_floor_speed_max_m_s': float(speeds.max()) if speeds.size else 0.0,
        'vehicle_payload_gap_min_m': float(gaps.min()) if gaps.size else None,
        'vehicle_radius_m': radius,
        'touchdown_offset_m': float(horizontal[-1]),
        'payload_lifted': bool(np.any(~on_floor)),
        'max_swing_mission_deg': [float(np.degrees(np.abs(theta[sel, i]).max()))
                                  if sel.any() else None for i in range(2)],
        'mission_s': round(sum(min(e, int(stamps_ns[-1])) - s for s, e in mission) / NS, 2),
        'damage_in_mission_s': None if damage_ns is None or mission_start is None
        else round((damage_ns - mission_start) / NS, 2),
        'sortie_s': round(float(t_s[-1]), 2),
    }


def plot_sortie(path: str | Path, t_s: np.ndarray, vehicle_m: np.ndarray, payload_m: np.ndarray,
                phases: list[tuple[float, str]], on_floor: np.ndarray, rest_height_m: float
                ) -> Path:
    """Heights over time with the phases shaded, and the top view of both paths."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (ax, top) = plt.subplots(1, 2, figsize=(14, 5), gridspec_kw={'width_ratios': [2, 1]})
    ends = [t for t, _ in phases[1:]] + [float(t_s[-1])]
    for (start, phase), end in zip(phases, ends):
        ax.axvspan(start, end, color=PHASE_COLOURS.get(phase, '0.9'), alpha=0.15, lw=0)
        ax.text(start, 1.0, f' {phase}', transform=ax.get_xaxis_transform(), va='top',
                fontsize=8)
    ax.plot(t_s, vehicle_m[:, 2], color='k', lw=1.2, label='vehicle z')
    ax.plot(t_s, payload_m[:, 2], color='tab:purple', lw=1.2, label='payload z')
    ax.axhline(rest_height_m, color='k', ls=':', lw=0.8, label='vehicle on its gear')
    ax.set_xlabel('t (s)')
    ax.set_ylabel('height above the floor (m)')
    ax.legend(loc='center right', fontsize=8)
    ax.set_title('sortie: heights and flight phases')
    top.plot(vehicle_m[:, 0], vehicle_m[:, 1], color='k', lw=1.0, label='vehicle')
    top.plot(payload_m[:, 0], payload_m[:, 1], color='tab:purple', lw=1.0, label='payload')
    top.scatter(payload_m[on_floor, 0], payload_m[on_floor, 1], s=4, color='tab:purple',
                label='payload on the floor')
    for k, what in ((0, 'start'), (-1, 'end')):
        top.scatter(*vehicle_m[k, :2], marker='s' if k == 0 else 'x', color='k', zorder=3)
        top.annotate(f'vehicle {what}', vehicle_m[k, :2], fontsize=8,
                     xytext=(4, 4), textcoords='offset points')
    top.set_aspect('equal', adjustable='datalim')
    top.set_xlabel('x (m)')
    top.set_ylabel('y (m)')
    top.legend(fontsize=8)
    top.set_title('top view')
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def sortie_table(f: dict[str, Any]) -> str:
    """The figures of :func:`sortie_from_bag` as a short table."""
    def fmt(v: Any, spec: str = '.3f') -> str:
        if v is None:
            return '-'
        if isinstance(v, float):
            return format(v, spec) if math.isfinite(v) else str(v)
        return str(v)
    phases = ' -> '.join(f'{p["phase"]} ({p["t_s"]:.1f} s)' for p in f['phases'])
    gap = f['vehicle_payload_gap_min_m']
    swing = f['max_swing_mission_deg']
    rows = [
        ('phases', phases),
        ('ended', f'{f["final_phase"]}; vehicle {fmt(f["plant_vehicle"])}, '
                  f'{"disarmed" if f["disarmed"] else "ARMED"}'
                  + (', CRASHED' if f['crashed'] else '')),
        ('payload on the floor, max speed', f'{fmt(f["payload_floor_speed_max_m_s"])} m/s'),
        ('vehicle over the payload, min gap',
         'never within its radius' if gap is None else f'{fmt(gap)} m'
         + (' (HIT)' if gap < 0 else '')),
        ('touchdown from the payload', f'{fmt(f["touchdown_offset_m"])} m '
                                       f'(vehicle radius {fmt(f["vehicle_radius_m"])} m)'),
        ('mission', f'{fmt(f["mission_s"], ".1f")} s, damage at '
                    f'{fmt(f["damage_in_mission_s"], ".1f")} s, max swing '
                    f'{fmt(swing[0], ".2f")} / {fmt(swing[1], ".2f")} deg'),
    ]
    width = max(len(k) for k, _ in rows)
    return '\n'.join(f'{k:<{width}}  {v}' for k, v in rows)
