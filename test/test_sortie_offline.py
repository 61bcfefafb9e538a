"""A sortie from the floor offline: fts-sim flies ground_sortie through the flight phases.

The same plan as fts-bringup's (the steps of core.flight.SortieSequencer) and the same phases
in front of the supervisor as the live controller's (core.flight.flight_supervise_step, which
its supervise_phase calls), flown by the one loop of core.closed_loop over the hybrid plant.
The figures are the ones test_ground_sortie asserts on the live bags, here from the log. The
compiled campaign kernel flies the same sortie: test_campaign_kernel holds its rows to these.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fts_aerial.analysis.sortie import sortie_figures, sortie_from_log
from fts_aerial.core.flight import Phase, SortieAction, SortiePlan, SortieSequencer
from fts_aerial.core.params import ParamsError


@pytest.fixture(scope='module')
def sortie():
    from fts_aerial.core.scenario import load_scenario
    return load_scenario('ground_sortie')


@pytest.mark.parametrize('controller', ['proposed', 'pd_ftdo'])
def test_offline_sortie_lands_disarmed_beside_an_undragged_payload(sortie, controller):
    from fts_aerial.sim.runner import run_closed_loop
    log = run_closed_loop(sortie, controller)
    assert log.sortie_failed is None and not log.crashed, log.events
    f = sortie_from_log(log, sortie)
    assert [p['phase'] for p in f['phases']] == \
        ['idle', 'takeoff', 'mission', 'landing', 'landed']
    assert f['landed'] and f['disarmed'] and f['thrust_final_n'] == 0.0
    assert f['payload_lifted'] and f['payload_floor_speed_max_m_s'] < 0.05, f
    assert f['vehicle_payload_gap_min_m'] > 0.05, f
    assert f['touchdown_offset_m'] == pytest.approx(0.5, abs=0.03)  # landing_offset_m
    assert f['damage_in_mission_s'] == pytest.approx(4.0, abs=0.02)
    assert max(f['max_swing_mission_deg']) < 10.0, f
    events = [text for _, _, text in log.events]
    # the cable came taut on the grounded payload before the tension lifted it
    assert events.index('plant: payload lifted off') > events.index('plant: cable taut')
    assert 'plant: vehicle landed' in events and 'plant: vehicle crashed' not in events
    # the goal was refused before the mission: it went out once the phase said so
    mission = next(t for t, ph in log.phases if ph == 'mission')
    accepted = [t for t, _, text in log.events if text.startswith('goal') and
                'accepted' in text and t > 0]
    assert accepted and accepted[0] >= mission


def test_ec_cannot_fly_the_sortie_and_aborts_without_a_drop(sortie):
    """No observer: ec thrusts for M + m with the payload still on the floor and hangs 0.2 m
    above its setpoints (the paper's e_z), so it never gets over the payload; the step times
    out into abort, which stalls as high (stepping aside from the payload under it): it holds
    there (a thrust cut would drop the vehicle into a crash) and the sortie fails, reported."""
    from fts_aerial.sim.cli import main
    from fts_aerial.sim.runner import run_closed_loop
    log = run_closed_loop(replace(sortie, duration_s=70.0), 'ec')
    assert [ph for _, ph in log.phases] == ['idle', 'takeoff', 'abort']
    assert 'not landed within the time limit' in log.sortie_failed
    assert not log.crashed
    events = [text for _, _, text in log.events]
    assert any(text.startswith('flight: abort: ') and 'not done' in text for text in events), \
        events
    assert log.thrust_n[-1] > 0.0  # still holding it up: no cut from 0.3 m
    assert main(['ground_sortie', '--controller', 'ec', '--quiet', '--duration', '40']) == 1


def test_the_figures_see_a_dragged_payload_and_a_vehicle_on_it(sortie):
    """Synthetic truth: the payload pulled 0.2 m/s along the floor, then the vehicle's gear
    below the payload's height within its radius."""
    t = np.arange(0, 200) * 10_000_000
    vehicle = np.column_stack([np.linspace(0.0, 0.4, 200), np.zeros(200), np.full(200, 1.0)])
    payload = np.column_stack([np.linspace(0.0, 0.4, 200) - 0.2, np.zeros(200), np.zeros(200)])
    payload[:, 0] = 0.2 * t / 1e9  # 0.2 m/s on the floor
    vehicle[150:, :] = payload[150:, :] + [0.1, 0.0, 0.05]  # gear 5 cm below the payload's top
    phases = [(0, 'mission'), (int(t[100]), 'landing')]
    f = sortie_figures(t, vehicle, payload, np.zeros((200, 2)), phases, sortie.vehicle,
                       sortie.ground, vehicle_mode='airborne', crashed=False, armed=True,
                       thrust_final_n=3.0, damage_ns=None)
    assert f['payload_floor_speed_max_m_s'] == pytest.approx(0.2, rel=1e-6)
    assert f['vehicle_payload_gap_min_m'] == pytest.approx(-0.05)
    assert not f['landed'] and not f['disarmed'] and f['final_phase'] == 'landing'


def test_the_sequencer_retries_take_off_and_names_what_went_wrong():
    plan = SortiePlan(mission_s=10.0, damage_after_s=2.0, rotor_damage=(0.1, 0, 0, 0))
    seq = SortieSequencer(plan, damage=True, disarm=True, takeoff_retry_s=3.0, retry_s=0.5)
    assert seq.next(0.0, Phase.IDLE) is SortieAction.TAKEOFF
    seq.result(0.0, SortieAction.TAKEOFF, False, 'takeoff refused: no fresh state')
    assert seq.next(0.2, Phase.IDLE) is None  # retried every 0.5 s
    assert seq.next(0.5, Phase.IDLE) is SortieAction.TAKEOFF
    seq.result(0.5, SortieAction.TAKEOFF, True)
    assert seq.next(1.0, Phase.TAKEOFF) is None
    assert seq.next(9.0, Phase.MISSION) is SortieAction.GOAL
    assert seq.next(10.0, Phase.MISSION) is None
    assert seq.next(11.0, Phase.MISSION) is SortieAction.DAMAGE
    assert seq.next(11.5, Phase.MISSION) is None
    assert seq.next(19.0, Phase.MISSION) is SortieAction.LAND
    seq.result(19.0, SortieAction.LAND, True, 'landing')
    assert seq.next(25.0, Phase.LANDING) is None
    assert seq.next(30.0, Phase.LANDED) is SortieAction.DISARM
    seq.result(30.0, SortieAction.DISARM, True)
    assert seq.next(30.5, Phase.LANDED) is None and not seq.finished
    assert seq.next(31.0, Phase.LANDED) is SortieAction.DONE
    assert seq.finished and seq.failed is None
    # an abort in the mission: it still waits for the landing, then says why
    seq = SortieSequencer(plan, damage=False, disarm=False)
    seq.next(0.0, Phase.IDLE)
    seq.result(0.0, SortieAction.TAKEOFF, True)
    assert seq.next(5.0, Phase.MISSION) is SortieAction.GOAL
    assert seq.next(7.0, Phase.MISSION) is None  # no damage: the caller cannot cut blades
    assert seq.next(8.0, Phase.ABORT) is None
    assert seq.next(20.0, Phase.LANDED) is None
    assert seq.next(21.0, Phase.LANDED) is SortieAction.DONE
    assert seq.failed == 'the mission ended in abort'
    # take-off refused for good
    seq = SortieSequencer(plan, damage=False, disarm=False, takeoff_retry_s=1.0)
    for t in np.arange(0.0, 1.01, 0.5):
        if seq.next(float(t), Phase.IDLE) is SortieAction.TAKEOFF:
            seq.result(float(t), SortieAction.TAKEOFF, False, 'refused')
    assert seq.next(1.6, Phase.IDLE) is SortieAction.DONE
    assert 'refused' in seq.failed and seq.finished


def test_sortie_keys_are_strict(tmp_path):
    from fts_aerial.core.scenario import find_params_file, load_scenario
    text = find_params_file('ground_sortie').read_text()
    root = find_params_file('ground_sortie').parent
    cases = [
        ('landing_offset_m: 0.5', 'landing_ofset_m: 0.5', 'sortie.flight.landing_ofset_m'),
        ('landing_offset_m: 0.5', 'landing_offset_m: 1.5', 'landing_offset_m'),
        ('damage_after_s: 4.0', 'damage_after_s: 40.0', 'sortie.damage_after_s'),
        ('initial_payload_position_m: [0.4, 0.0, 0.0]',
         'initial_payload_position_m: [1.4, 0.0, 0.0]', 'farther than the cable'),
    ]
    for old, new, named in cases:
        bad = tmp_path / 'bad.yaml'
        bad.write_text(text.replace(old, new).replace('vehicle_file: ', f'vehicle_file: {root}/')
                       .replace('gains_file: ', f'gains_file: {root}/')
                       .replace('estimator_file: ', f'estimator_file: {root}/'))
        with pytest.raises(ParamsError, match=named.replace('[', r'\[')):
            load_scenario(bad)
