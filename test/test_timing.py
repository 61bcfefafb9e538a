"""ReleaseClock: outputs leave at stamp + a recent percentile of readiness, bounded."""

import numpy as np
import pytest

from fts_aerial.core.timing import ReleaseClock

MS = 1_000_000
PERIOD = 10 * MS


def _feed(clock: ReleaseClock, latencies_ns, start=0):
    """Frames on a 10 ms grid, each ready ``latency`` after its stamp; their release instants."""
    out = []
    for k, lat in enumerate(latencies_ns):
        stamp = start + k * PERIOD
        out.append((stamp, stamp + lat, clock.release_ns(stamp, stamp + lat)))
    return out


def test_warmup_releases_when_ready():
    clock = ReleaseClock(95.0, window=100, warmup=20)
    for stamp, ready, release in _feed(clock, [MS] * 20):
        assert release == ready
    assert clock.phase_ns() == MS


def test_phase_is_the_percentile_of_the_window():
    rng = np.random.default_rng(3)
    lat = rng.integers(200_000, 1_400_000, size=200)
    clock = ReleaseClock(90.0, window=200, warmup=1, max_hold_ns=5 * MS)
    _feed(clock, lat)
    s = np.sort(lat)
    assert clock.phase_ns() == s[int(round(0.9 * (len(s) - 1)))]


def test_early_outputs_keep_the_period_and_late_ones_leave_at_once():
    rng = np.random.default_rng(7)
    lat = rng.normal(0.8 * MS, 0.15 * MS, size=1000).clip(0.3 * MS).astype(np.int64)
    clock = ReleaseClock(95.0, window=200, warmup=50, max_hold_ns=3 * MS)
    rel = _feed(clock, lat)[200:]
    phase_lat = np.array([r - s for s, _, r in rel])
    held = np.array([r > rd for _, rd, r in rel])
    late = np.array([r == rd for _, rd, r in rel])
    assert np.all(np.array([r >= rd for _, rd, r in rel]))  # never before ready
    assert 0.85 < held.mean() < 0.99  # about 95 % wait for the phase
    # those held leave at the same phase: their latency spread is far below the input's
    assert np.ptp(phase_lat[held]) < 0.2 * np.ptp(lat)
    # the release times keep the period better than the ready times did
    err_ready = np.abs(np.diff([rd for _, rd, _ in rel]) - PERIOD)
    err_release = np.abs(np.diff([r for _, _, r in rel]) - PERIOD)
    assert np.percentile(err_release, 50) < 0.25 * np.percentile(err_ready, 50)
    assert late.any()


def test_stalls_do_not_move_the_phase():
    rng = np.random.default_rng(11)
    normal = rng.integers(400_000, 900_000, size=180)
    stalls = rng.integers(20 * MS, 200 * MS, size=20)  # 10 % of the window, e.g. start-up
    clock = ReleaseClock(95.0, window=200, warmup=1, max_hold_ns=MS + MS // 2)
    _feed(clock, np.concatenate([stalls, normal]))
    s = np.sort(normal)
    assert clock.phase_ns() == s[int(round(0.95 * (len(s) - 1)))]


def test_hold_is_bounded():
    clock = ReleaseClock(100.0, window=50, warmup=1, max_hold_ns=MS // 2)
    _feed(clock, [5 * MS])  # one slow frame sets the phase to 5 ms
    stamp = 10 * PERIOD
    assert clock.release_ns(stamp, stamp + MS) == stamp + MS + MS // 2


def test_window_forgets_old_frames():
    clock = ReleaseClock(100.0, window=10, warmup=1, max_hold_ns=10 * MS)
    _feed(clock, [3 * MS] * 10)
    assert clock.phase_ns() == 3 * MS
    _feed(clock, [MS] * 10, start=100 * PERIOD)
    assert clock.phase_ns() == MS  # the busy spell has left the window


def test_off_releases_at_once_and_reset_restarts_warmup():
    off = ReleaseClock(0.0)
    assert not off.enabled
    assert all(r == rd for _, rd, r in _feed(off, [MS] * 300))
    assert off.phase_ns() is None
    on = ReleaseClock(95.0, warmup=5)
    _feed(on, [MS] * 5)
    assert on.phase_ns() == MS
    on.reset()
    assert on.phase_ns() is None


@pytest.mark.parametrize('kwargs', [{'percentile': -1.0}, {'percentile': 101.0},
                                    {'percentile': 95.0, 'window': 0},
                                    {'percentile': 95.0, 'max_hold_ns': -1}])
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(ValueError):
        ReleaseClock(**kwargs)
