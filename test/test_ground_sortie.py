"""ground_sortie end to end: fts-bringup flies a whole sortie from the floor, sim and sitl.

The vehicle stands on the floor with the payload beside it on a slack cable. Bringup takes off
through /fts/flight/takeoff, sends the goal in the mission phase, cuts rotor 2 by 10 % 2 s into
it, lands and disarms. An overlay, which bringup and the nodes both read, shortens the mission to
6 s and flies the phases faster than the defaults (climb 0.5, lift 0.15, descent and sideways 0.3
m/s): a 29 s sortie instead of 43 s. fts-sim flies it so with the payload at most 0.007 m/s on
the floor and the gear 0.18 m over it; the default speeds are flown offline
(test_sortie_offline.py) and by ``fts-bringup --scenario ground_sortie`` (docs/flight.md). The
bag's truth (fts_aerial.analysis.sortie) must show the phases in order, the vehicle landed and
disarmed, the payload never dragged (horizontal speed on the floor below 0.05 m/s) and never
under the vehicle's gear, the touchdown clear of it, and the mission's swing within the live
flights' limits (10 deg sim, 12 deg sitl).
"""

from __future__ import annotations

import json

import pytest

from live_helpers import Bringup, fresh_domain, loaded_host_preflight

pytestmark = pytest.mark.live

SWING_LIMIT_DEG = {'sim': 10.0, 'sitl': 12.0}


@pytest.mark.parametrize('profile', ['sim', 'sitl'])
def test_ground_sortie_lands_disarmed_beside_an_undragged_payload(profile, tmp_path):
    short = tmp_path / 'short_mission.yaml'  # 6 s of mission, the cut 2 s into it, faster
    short.write_text('/fts/plant:\n  ros__parameters:\n    scenario:\n      sortie:\n'
                     '        mission_s: 6.0\n        damage_after_s: 2.0\n        flight:\n'
                     '          landing_offset_m: 0.5\n          climb_speed_m_s: 0.5\n'
                     '          lift_speed_m_s: 0.15\n          descent_speed_m_s: 0.3\n'
                     '          horizontal_speed_m_s: 0.3\n')
    args = ['--profile', profile, '--scenario', 'ground_sortie', '--params', str(short)]
    if profile == 'sitl':
        args += [str(loaded_host_preflight(tmp_path))]
    run = Bringup(args, fresh_domain(), tmp_path / profile)
    code = run.wait(timeout=400)
    out = run.output()
    assert code == 0, out
    figures = json.loads((tmp_path / profile / 'sortie.json').read_text())
    assert [p['phase'] for p in figures['phases']] == \
        ['idle', 'takeoff', 'mission', 'landing', 'landed'], figures
    assert figures['landed'] and figures['disarmed'] and not figures['crashed'], figures
    if profile == 'sitl':
        assert figures['armed_final'] is False  # the bridge saw the vehicle disarm
        assert '/fts/mavlink/arm false: disarm: vehicle answered accepted' in out
    else:
        assert figures['thrust_final_n'] == 0.0  # the thrust cut is the sim's disarm
    assert figures['payload_lifted']
    assert figures['payload_floor_speed_max_m_s'] < 0.05, figures
    gap = figures['vehicle_payload_gap_min_m']
    assert gap is not None and gap > 0.05, figures  # flown over it, never onto it
    assert figures['touchdown_offset_m'] > figures['vehicle_radius_m'], figures
    assert figures['damage_in_mission_s'] == pytest.approx(2.0, abs=1.0), figures
    assert figures['mission_s'] == pytest.approx(6.0, abs=1.5), figures
    assert max(figures['max_swing_mission_deg']) < SWING_LIMIT_DEG[profile], figures
    assert 'cable taut' in run.log('plant') and 'vehicle landed' in run.log('plant')
