"""The compiled flight kernel against fts-sim's scalar runner: the same rows.

The issue's equivalence: for runs across the three controllers, damage on one to three rotors
and the world model's faults (lab mocap noise, a dropout, a payload occlusion, random frame
loss), with and without PX4's attitude loop, the compiled row equals the scalar one: final
position within 1e-6 m, max swing within 1e-4 deg, the recovery and divergence flags equal
(and every other metric column as close). The first compiled call compiles the kernel (or
loads it from numba's cache).
"""

from __future__ import annotations

import fcntl
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

CAMPAIGN = """\
/**:
  ros__parameters:
    campaign:
      name: kernel_equivalence
      scenario_file: {root}/params/flight_mocap_faults.yaml
      duration_s: 10.0
      controllers: [proposed, pd_ftdo, ec]
      seeds: [0, 1]
      stop_box_m: 3.0
      cases:
        one:
          time_s: 1.0
          fraction: {{rotor_2: 0.2}}
        adjacent:
          time_s: 1.0
          fraction: {{rotor_1: 0.15, rotor_2: 0.15}}
        three:
          time_s: 0.0
          fraction: {{rotor_1: 0.1, rotor_2: 0.1, rotor_3: 0.1}}
        crash:
          time_s: 2.0
          fraction: {{rotor_1: 0.5, rotor_3: 0.5}}
"""

LOOP_CAMPAIGN = """\
/**:
  ros__parameters:
    campaign:
      name: kernel_equivalence_px4
      scenario_file: {root}/params/flight_blade_damage.yaml
      params_files: [{root}/params/mocap_noise_lab.yaml, {root}/params/attitude_loop_px4.yaml]
      duration_s: 10.0
      controllers: [proposed, pd_ftdo, ec]
      seeds: [3]
      parameters:
        mocap_latency_s: 0.006
      cases:
        one_cut:
          time_s: 0.0
          cut_m: {{rotor_2: 0.02}}
"""


@pytest.fixture(scope='module')
def specs(tmp_path_factory) -> tuple[Path, Path]:
    """The two campaign files: the fault world, and PX4's attitude loop."""
    tmp = tmp_path_factory.mktemp('kernel')
    paths = (tmp / 'faults.yaml', tmp / 'px4.yaml')
    for path, text in zip(paths, (CAMPAIGN, LOOP_CAMPAIGN)):
        path.write_text(text.format(root=ROOT))
    return paths


@pytest.fixture(scope='module')
def campaigns(specs):
    from fts_aerial.campaign.spec import load_campaign
    return tuple(load_campaign(path) for path in specs)


def _close(a: float, b: float, tol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= tol * max(1.0, abs(a))


def test_compiled_rows_equal_scalar_rows(campaigns):
    from fts_aerial.campaign.batch import fly_compiled_run
    from fts_aerial.campaign.rows import METRIC_COLUMNS, fly
    faults, px4 = campaigns
    runs = [(faults, r) for r in faults.runs] + [(px4, r) for r in px4.runs]
    assert len(runs) >= 20
    flags = {'recovered': set(), 'diverged': set()}
    for campaign, run in runs:
        scalar, compiled = fly(campaign, run), fly_compiled_run(campaign, run)
        for axis in 'xyz':
            key = f'final_position_m_{axis}'
            assert _close(scalar[key], compiled[key], 1e-6), (run.run_id, key)
        for axis in 'xy':
            key = f'max_swing_deg_{axis}'
            assert _close(scalar[key], compiled[key], 1e-4), (run.run_id, key)
        for key in ('recovered', 'recovered_alt_mae', 'diverged', 'crashed'):
            assert scalar[key] == compiled[key], (run.run_id, key)
            flags.setdefault(key, set()).add(scalar[key])
        assert [k for k in METRIC_COLUMNS if not _close(scalar[k], compiled[k], 1e-6)] == [], \
            run.run_id
        assert {k: scalar[k] for k in scalar if k not in METRIC_COLUMNS and k != 'wall_s'} == \
            {k: compiled[k] for k in compiled if k not in METRIC_COLUMNS and k != 'wall_s'}
    # the set covers recovered and lost runs, and runs that crashed into the floor (case
    # crash: before the floor belonged to every world they fell out of the 3 m box; the
    # kernel's box is held to the runner's in test_compiled_flight_on_the_floor_is_the_...)
    assert flags['recovered'] == {True, False} and flags['diverged'] == {True, False}
    assert flags['crashed'] == {True, False}


def test_compiled_flight_is_the_runner_log_sample_by_sample(campaigns):
    """Every command row, not only the metrics: stamps, positions, swing, failsafe rows."""
    from fts_aerial.campaign.batch import fly_scenario_compiled
    from fts_aerial.sim.runner import run_closed_loop
    from fts_aerial.core.scenario import load_scenario
    scenario = load_scenario('flight_mocap_faults')
    for controller in ('proposed', 'ec'):
        log = run_closed_loop(scenario, controller).arrays()
        flight = fly_scenario_compiled(scenario, controller)
        rows = flight.rows
        assert np.array_equal(rows[:, 0].astype(np.int64), log['stamp_ns'])
        # the one loop, compiled and interpreted: the same numbers
        assert np.array_equal(rows[:, 1:4], log['position_m'])
        assert np.array_equal(rows[:, 7:9], log['swing_rad'])
        assert np.array_equal(rows[:, 9:13], log['motor_speeds_rad_s'])
        assert np.array_equal(rows[:, 13:16], log['force_hat_n'])
        assert np.array_equal(rows[:, 25] > 0.5, log['failsafe'])
        assert log['failsafe'].sum() > 0  # the dropout's failsafe commands are there
        assert not flight.diverged and flight.frames_lost > 0


def test_kernel_cache_follows_every_source(tmp_path):
    """The cached machine code is keyed by the core's sources too, not only the kernel's."""
    from fts_aerial.campaign.kernel import cache_dir, kernel_sources
    sources = kernel_sources()
    assert {p.name for p in sources} >= {'plant.py', 'ftdo.py', 'controllers.py', 'kernel.py'}
    copies = []
    for i, path in enumerate(sources):
        copy = tmp_path / f'{i}_{path.name}'
        copy.write_bytes(path.read_bytes())
        copies.append(copy)
    first = cache_dir(copies, str(tmp_path / 'cache'))
    assert first is not None and Path(first).is_dir()
    assert cache_dir(copies, str(tmp_path / 'cache')) == first
    plant = next(p for p in copies if p.name.endswith('_plant.py'))
    plant.write_bytes(plant.read_bytes() + b'\n# changed\n')
    assert cache_dir(copies, str(tmp_path / 'cache')) != first


def test_cli_flies_the_compiled_kernel(specs, campaigns, tmp_path):
    """fts-campaign's default: the compiled kernel on the local pool, rows as in-process."""
    from fts_aerial.campaign.batch import fly_compiled_run
    from fts_aerial.campaign.store import read_rows
    from test_campaign_engine import assert_same_rows
    faults, _ = campaigns
    out = tmp_path / 'out'
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.campaign.cli', str(specs[0]), '--out',
                           str(out), '--workers', '2'], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert 'compiled kernel' in proc.stderr
    rows = read_rows(out / 'runs.parquet')
    assert_same_rows(rows, [fly_compiled_run(faults, run) for run in faults.runs])
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['kernel'] == 'compiled' and summary['engine'] == 'local'
    assert summary['runs'] == len(faults.runs)


def test_compiled_flight_on_the_floor_is_the_runner_log():
    """The hybrid plant compiled: hover at 1.2 m over a floor, one rotor cut at 2 s. At 25 % the
    payload touches down, is dragged up again and the vehicle recovers; at 40 % it crashes, at
    the same instant and impact speed compiled and interpreted, and the campaign's columns of
    the crash are equal. In free space (only in code now) the 40 % run falls out of a 0.5 m
    stop box instead, compiled as interpreted."""
    from dataclasses import replace

    from fts_aerial.campaign.batch import fly_scenario_compiled
    from fts_aerial.campaign.kernel import STATUS_CRASHED, STATUS_LEFT_BOX, STATUS_OK
    from fts_aerial.campaign.rows import damage_marks
    from fts_aerial.analysis.series import series_from_log
    from fts_aerial.core.metrics import compute_metrics
    from fts_aerial.core.plant import GroundParams
    from fts_aerial.core.world import DamageEvent
    from fts_aerial.sim.runner import run_closed_loop
    from fts_aerial.core.scenario import load_scenario
    base = load_scenario('flight_blade_damage')
    seen = set()
    for fraction, controller in ((0.25, 'proposed'), (0.25, 'ec'), (0.4, 'proposed')):
        scenario = replace(base, ground=GroundParams(), goal_m=(0.0, 0.0, 1.2),
                           initial_position_m=(0.0, 0.0, 1.2), duration_s=8.0,
                           damage=(DamageEvent(2.0, 1, fraction),))
        log = run_closed_loop(scenario, controller)
        arrays = log.arrays()
        flight = fly_scenario_compiled(scenario, controller)
        rows = flight.rows
        assert np.array_equal(rows[:, 0].astype(np.int64), arrays['stamp_ns'])
        assert np.abs(rows[:, 1:4] - arrays['position_m']).max() < 1e-9
        assert np.abs(rows[:, 7:9] - arrays['swing_rad']).max() < 1e-9
        assert flight.status == (STATUS_CRASHED if log.crashed else STATUS_OK)
        events = [text for _, _, text in log.events]
        assert 'plant: payload on the floor' in events
        seen.add(log.crashed)
        if log.crashed:
            assert flight.crash.time_s == log.crash.time_s
            assert abs(flight.crash.speed_m_s - log.crash.speed_m_s) < 1e-9
            assert abs(flight.crash.vertical_speed_m_s - log.crash.vertical_speed_m_s) < 1e-9
            assert log.crash.speed_m_s > 1.0 and 2.0 < log.crash.time_s < 8.0
            kernel = compute_metrics(flight.series(scenario, controller).flight(),
                                     scenario=scenario.name, controller=controller)
            runner = compute_metrics(series_from_log(log, damage_marks(scenario)).flight(),
                                     scenario=scenario.name, controller=controller)
            assert kernel['crashed'] and runner['crashed']
            for key in ('crash_time_s', 'impact_speed_m_s', 'impact_vertical_speed_m_s'):
                assert abs(kernel[key] - runner[key]) < 1e-9, key
        else:
            assert flight.crash is None and log.crash is None
    assert seen == {True, False}
    boxed = replace(scenario, ground=None, stop_box_m=0.5)  # the 40 % cut, in free space
    log = run_closed_loop(boxed, 'proposed')
    flight = fly_scenario_compiled(boxed, 'proposed')
    assert flight.status == STATUS_LEFT_BOX and log.diverged and not log.crashed
    assert np.array_equal(flight.rows[:, 0].astype(np.int64), log.arrays()['stamp_ns'])
    assert np.abs(flight.rows[:, 1:4] - log.arrays()['position_m']).max() < 1e-9


SORTIE_CAMPAIGN = """\
/**:
  ros__parameters:
    campaign:
      name: kernel_equivalence_sortie
      scenario_file: {root}/params/ground_sortie.yaml
      duration_s: 60.0
      controllers: [proposed, pd_ftdo]
      seeds: 1
      cases:
        early:
          time_s: 10.0
          fraction: {{rotor_1: 0.1}}
        late:
          time_s: 25.0
          fraction: {{rotor_2: 0.2}}
"""


def _same_log(rows: np.ndarray, log: dict) -> None:
    """The kernel's rows are the runner's log, number for number."""
    assert np.array_equal(rows[:, 0].astype(np.int64), log['stamp_ns'])
    assert np.array_equal(rows[:, 1:4], log['position_m'])
    assert np.array_equal(rows[:, 4:7], log['goal_m'])
    assert np.array_equal(rows[:, 7:9], log['swing_rad'])
    assert np.array_equal(rows[:, 9:13], log['motor_speeds_rad_s'])
    assert np.array_equal(rows[:, 13:16], log['force_hat_n'])
    assert np.array_equal(rows[:, 16:19], log['force_true_n'])
    assert np.array_equal(rows[:, 25] > 0.5, log['failsafe'])


def test_compiled_sortie_is_the_runner_log_sample_by_sample():
    """ground_sortie from the floor to landed (proposed, pd_ftdo) and ec's abort that holds
    in the air: the kernel flies the flight phases and the sortie plan itself (take-off, the
    goal through the fence, the blade cut 4 s into the mission, landing, the end a second
    after), and its rows are fts-sim's, every number. The cut is the world's from its instant
    on (no true disturbance before it), and a damage event of the world after it keeps it:
    rotor 2 cut by 0.1 by the sortie, rotor 1 by 0.2 at 25 s, both from then on."""
    from dataclasses import replace

    from fts_aerial.campaign.batch import fly_scenario_compiled
    from fts_aerial.core.damage import blade_damage_coefficients
    from fts_aerial.core.scenario import load_scenario
    from fts_aerial.core.world import DamageEvent
    from fts_aerial.sim.runner import run_closed_loop
    sortie = load_scenario('ground_sortie')
    after = replace(sortie, duration_s=60.0, damage=(DamageEvent(25.0, 1, 0.2),))
    for scenario, controller in ((sortie, 'proposed'), (sortie, 'pd_ftdo'),
                                 (replace(sortie, duration_s=40.0), 'ec'), (after, 'proposed')):
        log = run_closed_loop(scenario, controller)
        arrays = log.arrays()
        flight = fly_scenario_compiled(scenario, controller)
        _same_log(flight.rows, arrays)
        assert not flight.diverged and not log.diverged
        if controller == 'ec':
            assert [ph for _, ph in log.phases] == ['idle', 'takeoff', 'abort']
            continue
        assert log.sortie_failed is None and log.phases[-1][1] == 'landed'
        # the run ended with the sortie: a second after landing, long before its time limit
        assert flight.rows[-1, 0] * 1e-9 < log.phases[-1][0] * 1e-9 + 1.1 < scenario.duration_s
        cut_ns = next(t for t, _, text in log.events if text.startswith('sortie: rotor damage'))
        t = flight.rows[:, 0]
        force_true = np.abs(flight.rows[:, 16:19]).max(axis=1)
        landing_ns = next(t for t, ph in log.phases if ph == 'landing')
        assert force_true[t < cut_ns].max() == 0.0
        assert force_true[(t > cut_ns) & (t < landing_ns)].min() > 0.0
        zeta = arrays['zeta_f'][-1]
        want = np.ones(4)
        want[1] = blade_damage_coefficients(0.1)[0]
        if scenario is after:
            want[0] = blade_damage_coefficients(0.2)[0]
            assert cut_ns < 25e9
            # the rotors' true torque after 25 s is both cuts', not rotor 1's alone
            late = flight.rows[t > 25e9]
            both, alone = scenario.world.mixer(scenario.vehicle), \
                scenario.world.mixer(scenario.vehicle)
            nominal = np.array(both.actual_rows).reshape(4, 4)
            both.set_damage(2, 0.1)
            for mixer in (both, alone):
                mixer.set_damage(1, 0.2)
            squares = late[:, 9:13] ** 2
            for mixer, equal in ((both, True), (alone, False)):
                torque = squares @ (np.array(mixer.actual_rows).reshape(4, 4) - nominal)[1:].T
                assert bool(np.abs(torque - late[:, 22:25]).max() < 1e-9) == equal
        assert np.array_equal(zeta, want)


def test_a_sortie_campaign_row_is_the_scalar_row(tmp_path):
    """A campaign over ground_sortie with a blade cut in the take-off and one after the
    sortie's own, on the sortie's rotor: each compiled row is the scalar runner's, every
    column (but the wall time)."""
    from fts_aerial.campaign.batch import fly_compiled_run
    from fts_aerial.campaign.rows import fly
    from fts_aerial.campaign.spec import load_campaign
    from test_campaign_engine import assert_same_rows
    spec = tmp_path / 'sortie.yaml'
    spec.write_text(SORTIE_CAMPAIGN.format(root=ROOT))
    campaign = load_campaign(spec)
    assert len(campaign.runs) == 4
    assert all(campaign.scenario(r).sortie is not None for r in campaign.runs)
    scalar = [fly(campaign, run) for run in campaign.runs]
    assert_same_rows([fly_compiled_run(campaign, run) for run in campaign.runs], scalar)
    assert not any(r['diverged'] or r['crashed'] for r in scalar)


def test_cli_flies_a_sortie_campaign_compiled(tmp_path):
    """fts-campaign flies a sortie scenario with the compiled kernel (no --scalar needed), and
    its row is the scalar runner's."""
    from fts_aerial.campaign.rows import fly
    from fts_aerial.campaign.spec import load_campaign
    from fts_aerial.campaign.store import read_rows
    from conftest import sortie_campaign_spec
    from test_campaign_engine import assert_same_rows
    spec = sortie_campaign_spec(tmp_path)
    out = tmp_path / 'out'
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.campaign.cli', str(spec), '--out',
                           str(out), '--workers', '1'], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert 'compiled kernel' in proc.stderr
    campaign = load_campaign(spec)
    assert_same_rows(read_rows(out / 'runs.parquet'),
                     [fly(campaign, run) for run in campaign.runs])
    assert json.loads((out / 'summary.json').read_text())['kernel'] == 'compiled'


def _waiting_on_a_lock(pid: int) -> bool:
    """Whether ``pid`` is blocked on a file lock (a ``->`` line of /proc/locks)."""
    with open('/proc/locks') as f:
        return any('->' in line and f' {pid} ' in line for line in f)


def test_a_process_waits_for_the_one_compiling_the_kernel_then_loads_it():
    """Processes starting at once on a cold cache compile the kernel once: one that needs it
    while another holds the cache's compile lock waits for it (then loads what it wrote)."""
    from fts_aerial.campaign.batch import warm_up
    from fts_aerial.campaign.kernel import compile_lock_path
    warm_up()  # here: what the waiting process will load
    path = compile_lock_path()
    assert path is not None
    with open(path, 'a') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # as a process compiling it
        proc = subprocess.Popen([sys.executable, '-c', 'from fts_aerial.campaign.batch import '
                                 'warm_up; print(f"ready {warm_up():.3f}")'], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + 120.0
        while not _waiting_on_a_lock(proc.pid):
            assert proc.poll() is None, f'it did not wait: {proc.communicate()[0]}'
            assert time.monotonic() < deadline, 'it never reached the lock'
            time.sleep(0.05)
    out = proc.communicate(timeout=300)[0]
    assert proc.returncode == 0 and out.startswith('ready '), out


def rough_world_effects():
    """Every effect of the world at once, strong enough to matter in a 6 s flight."""
    from fts_aerial.core.effects import (Battery, BladeImbalance, DragModel, GroundEffect, Gust,
                                         MotorModel, PayloadDrag, Turbulence, WindModel,
                                         WorldEffects)
    return WorldEffects(
        motors=MotorModel(0.0125, 0.025, speed_noise_std_rad_s=8.0),
        drag=DragModel(1.75e-4, 1e-6, 0.05),
        payload_drag=PayloadDrag(0.01),
        wind=WindModel(velocity_m_s=(0.8, -0.3, 0.0),
                       gusts=(Gust(2.5, 1.0, (1.0, 0.5, 0.0)),),
                       turbulence=Turbulence((0.3, 0.3, 0.2), (2.0, 2.0, 1.0), 1.0, 'indoor')),
        ground_effect=GroundEffect(0.127),
        blade_imbalance=BladeImbalance((2,), (2e-4,), (0.11,), (1.0,)),
        battery=Battery((0.0, 600.0), (16.8, 14.8)))


def test_compiled_flight_in_the_rough_world_is_the_runner_log():
    """Every effect on (motors with their speed noise, drags, wind with a gust and turbulence,
    ground effect near the floor, an imbalance after the cut, battery sag), the gyro's noise
    and a vehicle as built (heavier, stronger rotors, its centre of mass off centre), a 4 ms
    link: the kernel's rows
    are the runner's, sample by sample: both fly the one loop of core.closed_loop, to 1e-12
    (the motors' speed noise is drawn by its filter compiled for the kernel, interpreted for
    fts-sim: they round the last bit differently). Then through PX4's attitude loop with the
    link's float32 setpoint: within 1e-6 m (compiled and interpreted, the autopilot's maths
    round differently in the last bit, which six seconds of closed loop carry to
    nanometres)."""
    from dataclasses import replace

    from fts_aerial.campaign.batch import fly_scenario_compiled
    from fts_aerial.core.plant import GroundParams
    from fts_aerial.core.world import DamageEvent
    from fts_aerial.sim.runner import run_closed_loop
    from fts_aerial.core.scenario import load_scenario
    from fts_aerial.core.autopilot import AttitudeLoop, LinkModel
    from fts_aerial.core.world import ImuModel
    base = load_scenario('flight_mocap_faults')
    scenario = replace(base, effects=rough_world_effects(), ground=GroundParams(floor_z_m=0.0),
                       imu=ImuModel(), com_offset_m=(0.004, -0.003),
                       link=LinkModel(command_latency_s=0.004),
                       true_vehicle=replace(base.vehicle, mass_quad_kg=1.52, thrust_coeff=1.25e-5,
                                            inertia_kg_m2=((0.0125, 0.0, 0.0), (0.0, 0.0118, 0.0),
                                                           (0.0, 0.0, 0.019))),
                       initial_position_m=(0.0, 0.0, 1.3), goal_m=(0.5, 0.0, 1.3),
                       duration_s=6.0, damage=(DamageEvent(1.0, 2, 0.15),))
    from fts_aerial.core.effects import WorldEffects
    ideal = replace(scenario, imu=None, effects=WorldEffects(), true_vehicle=None,
                    com_offset_m=(0.0, 0.0))
    px4 = replace(scenario, attitude_loop=AttitudeLoop(),
                  link=LinkModel(command_latency_s=0.004, float32=True))
    for sc, controller, tol in ((scenario, 'proposed', 1e-12), (scenario, 'pd_ftdo', 1e-12),
                                (px4, 'proposed', 1e-6)):
        log = run_closed_loop(sc, controller).arrays()
        flight = fly_scenario_compiled(sc, controller)
        rows = flight.rows
        assert np.array_equal(rows[:, 0].astype(np.int64), log['stamp_ns'])
        assert np.abs(rows[:, 1:4] - log['position_m']).max() <= tol
        assert np.abs(rows[:, 7:9] - log['swing_rad']).max() <= tol
        assert np.abs(rows[:, 13:16] - log['force_hat_n']).max() <= tol
        assert not flight.diverged
    rows = fly_scenario_compiled(scenario, 'proposed').rows
    # and the effects are there: the same flight in the ideal world differs
    calm = fly_scenario_compiled(ideal, 'proposed').rows
    n = min(len(calm), len(rows))
    assert np.abs(calm[:n, 1:4] - rows[:n, 1:4]).max() > 0.01


def test_compiled_flight_with_the_fusing_estimator_on_slow_late_mocap_is_the_runner_log():
    """params/mocap_30hz.yaml over the fault scenario (its noise, dropout, occlusion, frame
    loss): 30 Hz frames 40 ms late, the IMU at 100 Hz, the fusing estimator. The kernel's
    rows are the runner's sample by sample, and a state reached the controller at every IMU
    report (one command per control period), not at every frame."""
    from fts_aerial.campaign.batch import fly_scenario_compiled
    from fts_aerial.core.scenario import load_scenario
    from fts_aerial.sim.runner import run_closed_loop
    scenario = load_scenario('flight_mocap_faults', [ROOT / 'params' / 'mocap_30hz.yaml'])
    assert scenario.estimator.kind == 'fusing'
    log = run_closed_loop(scenario, 'proposed').arrays()
    flight = fly_scenario_compiled(scenario, 'proposed')
    rows = flight.rows
    assert np.array_equal(rows[:, 0].astype(np.int64), log['stamp_ns'])
    assert np.array_equal(rows[:, 1:4], log['position_m'])
    assert np.array_equal(rows[:, 7:9], log['swing_rad'])
    assert np.array_equal(rows[:, 13:16], log['force_hat_n'])
    sent = rows[rows[:, 25] < 0.5, 0].astype(np.int64)
    assert np.median(np.diff(sent)) == 10_000_000  # the control rate, on 30 Hz frames
    assert not flight.diverged


FEEDBACK_CAMPAIGN = """\
/**:
  ros__parameters:
    campaign:
      name: feedback_small
      scenario_file: {root}/params/flight_blade_damage.yaml
      params_files: [{root}/params/mocap_noise_lab.yaml, {root}/params/mocap_30hz.yaml]
      duration_s: 10.0
      initial_position_m: [0.0, 0.0, 1.5]
      goal_m: [0.0, 0.0, 1.5]
      controllers: [proposed]
      estimators: [alpha_beta, fusing]
      seeds: 1
      recovery: {{window_s: 2.0}}
      parameters:
        mocap_rate_hz: [100.0, 10.0]
        mocap_latency_s: [0.006, 0.08]
      cases:
        one:
          time_s: 1.0
          fraction: {{rotor_1: 0.2}}
"""


def test_a_feedback_campaign_flies_each_estimator_at_each_rate_and_latency(tmp_path):
    """fts-campaign on a rate x latency grid with both estimators: each run flies its own
    mocap and estimator in the compiled kernel (its rows are the scalar runner's), and the
    summary and the figure say where each estimator stops."""
    from fts_aerial.campaign.rows import fly
    from fts_aerial.campaign.spec import load_campaign
    from fts_aerial.campaign.store import read_rows
    spec = tmp_path / 'feedback.yaml'
    spec.write_text(FEEDBACK_CAMPAIGN.format(root=ROOT))
    campaign = load_campaign(spec)
    assert [r.run_id for r in campaign.runs[:5]] == [
        'one/proposed/alpha_beta/g000/s000', 'one/proposed/alpha_beta/g001/s000',
        'one/proposed/alpha_beta/g002/s000', 'one/proposed/alpha_beta/g003/s000',
        'one/proposed/fusing/g000/s000']
    sc = campaign.scenario(campaign.runs[7])
    assert (sc.estimator.kind, sc.mocap.rate_hz, sc.mocap.latency_s, sc.imu_rate_hz) == \
        ('fusing', 10.0, 0.08, 100.0)
    out = tmp_path / 'out'
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.campaign.cli', str(spec), '--out',
                           str(out), '--workers', '2'], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    rows = {r['run_id']: r for r in read_rows(out / 'runs.parquet')}
    assert {r['estimator'] for r in rows.values()} == {'alpha_beta', 'fusing'}
    slowest = campaign.runs[7]  # fusing, 10 Hz, 80 ms: as the scalar runner flies it
    scalar = fly(campaign, slowest)
    for key in ('final_position_m_x', 'final_position_m_z', 'max_swing_deg_x'):
        assert math.isclose(rows[slowest.run_id][key], scalar[key], rel_tol=1e-6, abs_tol=1e-9)
    summary = json.loads((out / 'summary.json').read_text())
    groups = summary['cases']['one']
    assert set(groups) == {'proposed/alpha_beta', 'proposed/fusing'}
    fused = groups['proposed/fusing']
    assert [(c['mocap_rate_hz'], c['mocap_latency_s']) for c in fused['feedback']] == [
        (10.0, 0.006), (10.0, 0.08), (100.0, 0.006), (100.0, 0.08)]
    assert set(fused['slowest_rate_recovered_every_seed']) == {'6', '80'}
    # the fusing estimator holds the hover at 10 Hz and 80 ms: every run recovered; the
    # alpha-beta trackers, holding the last state between frames and taking a late frame as
    # new, do not
    assert fused['slowest_rate_recovered_every_seed'] == {'6': 10.0, '80': 10.0}, fused
    plain = groups['proposed/alpha_beta']
    assert plain['slowest_rate_recovered_every_seed']['80'] != 10.0, plain
    assert (out / 'feedback_one.png').stat().st_size > 10_000
