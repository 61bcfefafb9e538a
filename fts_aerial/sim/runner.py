"""Offline closed loop.

Plant at 1 kHz (RK4 substeps of 1 ms), simulated mocap, the estimator maths the live node uses,
the controller at its rate with zero-order hold, the damaged mixer.

All times are int nanoseconds on one grid so that logs, bags and metrics line up exactly.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from fts_aerial.core.controllers import ControlOutput, GeometricController, make_controller
from fts_aerial.core.damage import Mixer, MixerOutput
from fts_aerial.core.estimator import Estimator, EstimatorOutput
from fts_aerial.core.plant import Plant, PlantState
from fts_aerial.core.so3 import exp_so3, rot_to_quat, rot_z
from fts_aerial.sim.scenario import Scenario

__all__ = ['SimLog', 'run_closed_loop', 'initial_state', 'MocapSample']

NS = 1_000_000_000


@dataclass
class MocapSample:
    """One simulated mocap frame (world ENU, m; quaternion w, x, y, z)."""

    stamp_ns: int
    quad_position: np.ndarray
    quad_quaternion_wxyz: np.ndarray
    payload_position: np.ndarray


@dataclass
class SimLog:
    """Time series of one run, one row per control step (arrays stacked at the end).

    Truth fields are the plant's; ``est_*`` the estimator's; command fields what the controller
    sent; ``force_true_n``/``torque_true_nm`` the lumped disturbance the damage causes (actual
    minus nominal rotor wrench; force in world, torque in body).
    """

    scenario: str
    controller: str
    stamp_ns: list[int] = field(default_factory=list)
    est_stamp_ns: list[int] = field(default_factory=list)
    position_m: list[np.ndarray] = field(default_factory=list)
    velocity_m_s: list[np.ndarray] = field(default_factory=list)
    swing_rad: list[np.ndarray] = field(default_factory=list)
    swing_rate_rad_s: list[np.ndarray] = field(default_factory=list)
    rotation: list[np.ndarray] = field(default_factory=list)
    angular_velocity_rad_s: list[np.ndarray] = field(default_factory=list)
    payload_position_m: list[np.ndarray] = field(default_factory=list)
    est_position_m: list[np.ndarray] = field(default_factory=list)
    est_velocity_m_s: list[np.ndarray] = field(default_factory=list)
    est_swing_rad: list[np.ndarray] = field(default_factory=list)
    est_swing_rate_rad_s: list[np.ndarray] = field(default_factory=list)
    goal_m: list[np.ndarray] = field(default_factory=list)
    thrust_n: list[float] = field(default_factory=list)
    torque_nm: list[np.ndarray] = field(default_factory=list)
    rotation_desired: list[np.ndarray] = field(default_factory=list)
    angular_velocity_desired_rad_s: list[np.ndarray] = field(default_factory=list)
    virtual_goal_m: list[np.ndarray] = field(default_factory=list)
    force_hat_n: list[np.ndarray] = field(default_factory=list)
    torque_hat_nm: list[np.ndarray] = field(default_factory=list)
    force_true_n: list[np.ndarray] = field(default_factory=list)
    torque_true_nm: list[np.ndarray] = field(default_factory=list)
    motor_speeds_rad_s: list[np.ndarray] = field(default_factory=list)
    zeta_f: list[np.ndarray] = field(default_factory=list)
    wall_time_s: float = 0.0
    mocap: list[MocapSample] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        """Every series as a stacked numpy array (time in s as ``t_s``)."""
        out: dict[str, np.ndarray] = {}
        for name, value in self.__dict__.items():
            if isinstance(value, list) and name != 'mocap':
                out[name] = np.asarray(value)
        out['t_s'] = np.asarray(self.stamp_ns, dtype=np.int64) * 1e-9
        out['stamp_ns'] = np.asarray(self.stamp_ns, dtype=np.int64)
        return out


def initial_state(scenario: Scenario) -> PlantState:
    """At rest at the scenario's initial position and yaw, payload straight below."""
    return PlantState(position=np.array(scenario.initial_position_m, dtype=float),
                      rotation=rot_z(scenario.initial_yaw_rad))


def run_closed_loop(scenario: Scenario, controller: str | GeometricController, *,
                    duration_s: float | None = None, keep_mocap: bool = False,
                    command_latency_s: float = 0.0,
                    progress: Callable[[float], None] | None = None) -> SimLog:
    """Fly ``scenario`` with ``controller`` and return the log.

    Args:
        scenario: the loaded scenario.
        controller: a name (``proposed``, ``pd_ftdo``, ``ec``) or a controller object.
        duration_s: overrides the scenario's duration.
        keep_mocap: also keep every simulated mocap frame (for bag writing).
        command_latency_s: the command reaches the rotors this long after the state sample it
            was computed from (the live graph's transport and compute time).
        progress: called now and then with the fraction done.
    """
    veh = scenario.vehicle
    ctrl = controller if isinstance(controller, GeometricController) else \
        make_controller(controller, veh, scenario.gains)
    ctrl.reset()
    duration_ns = int(round((duration_s if duration_s is not None else scenario.duration_s) * NS))
    control_ns = int(round(NS / scenario.gains.rate_hz))
    mocap_ns = int(round(NS / scenario.mocap.rate_hz))
    latency_ns = int(round(scenario.mocap.latency_s * NS))
    plant = Plant(veh, initial_state(scenario))
    mixer = Mixer(veh)
    estimator = Estimator(scenario.estimator)
    rng = np.random.default_rng(scenario.mocap.seed)
    pos_std = scenario.mocap.position_noise_std_m
    rot_std = scenario.mocap.orientation_noise_std_rad
    goal = np.array(scenario.goal_m, dtype=float)
    events = [(int(round(e.time_s * NS)), e) for e in scenario.damage]
    log = SimLog(scenario=scenario.name, controller=ctrl.name)
    pending: deque[MocapSample] = deque()

    def capture(stamp_ns: int) -> MocapSample:
        st = plant.state
        quad_p = st.position + (rng.normal(0.0, pos_std, 3) if pos_std > 0 else 0.0)
        payload_p = plant.payload_position + (rng.normal(0.0, pos_std, 3) if pos_std > 0
                                              else 0.0)
        rot = st.rotation @ exp_so3(rng.normal(0.0, rot_std, 3)) if rot_std > 0 else st.rotation
        return MocapSample(stamp_ns, quad_p, rot_to_quat(rot), payload_p)

    # the wrench held by the zero-order hold
    applied_thrust, applied_torque = 0.0, np.zeros(3)
    cmd_latency_ns = int(round(command_latency_s * NS))
    queued: deque[tuple[int, float, np.ndarray]] = deque()
    est_out = None
    t_ns = 0
    next_control = 0
    next_mocap = 0
    wall0 = time.perf_counter()
    report_every = max(1, duration_ns // 20)
    next_report = report_every
    while t_ns <= duration_ns:
        while events and events[0][0] <= t_ns:
            mixer.set_damage(events[0][1].rotor, events[0][1].fraction)
            events.pop(0)
        if t_ns >= next_mocap:
            sample = capture(t_ns)
            pending.append(sample)
            if keep_mocap:
                log.mocap.append(sample)
            next_mocap += mocap_ns
        while pending and pending[0].stamp_ns + latency_ns <= t_ns:
            s = pending.popleft()
            estimator.add_payload(s.stamp_ns, s.payload_position)
            estimator.add_gyro(s.stamp_ns, plant.state.angular_velocity)
            out = estimator.add_quad_pose(s.stamp_ns, s.quad_position, s.quad_quaternion_wxyz)
            if out is not None:
                est_out = out
        if t_ns >= next_control:
            truth = plant.state
            if est_out is not None:
                cmd = ctrl.update(est_out.state, goal, control_ns * 1e-9)
                rotor = mixer.apply(cmd.thrust_n, cmd.torque_nm)
                if cmd_latency_ns > 0:
                    queued.append((t_ns + cmd_latency_ns, cmd.thrust_n, cmd.torque_nm))
                else:
                    applied_thrust, applied_torque = rotor.thrust_n, rotor.torque_nm
                _record(log, t_ns, truth, plant, est_out, goal, cmd, rotor, mixer)
            next_control += control_ns
        while queued and queued[0][0] <= t_ns:
            _, f_cmd, tau_cmd = queued.popleft()
            late = mixer.apply(f_cmd, tau_cmd)
            applied_thrust, applied_torque = late.thrust_n, late.torque_nm
        if t_ns >= duration_ns:
            break
        t_next = min(next_control, next_mocap, duration_ns,
                     min((e[0] for e in events), default=duration_ns))
        if pending:
            t_next = min(t_next, pending[0].stamp_ns + latency_ns)
        if queued:
            t_next = min(t_next, queued[0][0])
        t_next = max(t_next, t_ns + 1)
        plant.step(applied_thrust, applied_torque, (t_next - t_ns) * 1e-9)
        t_ns = t_next
        if progress is not None and t_ns >= next_report:
            progress(t_ns / duration_ns)
            next_report += report_every
    log.wall_time_s = time.perf_counter() - wall0
    return log


def _record(log: SimLog, t_ns: int, truth: PlantState, plant: Plant, est_out: EstimatorOutput,
            goal: np.ndarray, cmd: ControlOutput, rotor: MixerOutput, mixer: Mixer) -> None:
    rot = truth.rotation
    est = est_out.state
    log.stamp_ns.append(t_ns)
    log.est_stamp_ns.append(est_out.stamp_ns)
    log.position_m.append(truth.position)
    log.velocity_m_s.append(truth.velocity)
    log.swing_rad.append(truth.swing)
    log.swing_rate_rad_s.append(truth.swing_rate)
    log.rotation.append(rot)
    log.angular_velocity_rad_s.append(truth.angular_velocity)
    log.payload_position_m.append(plant.payload_position)
    log.est_position_m.append(est.position)
    log.est_velocity_m_s.append(est.velocity)
    log.est_swing_rad.append(est.swing)
    log.est_swing_rate_rad_s.append(est.swing_rate)
    log.goal_m.append(goal.copy())
    log.thrust_n.append(cmd.thrust_n)
    log.torque_nm.append(cmd.torque_nm)
    log.rotation_desired.append(cmd.rotation_desired)
    log.angular_velocity_desired_rad_s.append(cmd.angular_velocity_desired)
    log.virtual_goal_m.append(cmd.virtual_goal_m)
    log.force_hat_n.append(cmd.force_disturbance_hat_n)
    log.torque_hat_nm.append(cmd.torque_disturbance_hat_nm)
    log.force_true_n.append((rotor.thrust_n - rotor.nominal_thrust_n) * rot[:, 2])
    log.torque_true_nm.append(rotor.torque_nm - rotor.nominal_torque_nm)
    log.motor_speeds_rad_s.append(rotor.motor_speeds_rad_s)
    log.zeta_f.append(mixer.zeta_f.copy())
