"""The autopilot's clock on this machine's (core.clock_sync): closed-form offsets."""

from __future__ import annotations

from fts_aerial.core.clock_sync import BOOT_TIME, TIMESYNC, UNKNOWN, ClockOffset

OFFSET = 1_734_500_000_123_456_789  # local = remote + OFFSET [ns]


def test_unknown_until_a_message_or_an_answer_then_the_arrival_bound():
    c = ClockOffset()
    assert c.source == UNKNOWN and c.offset_ns is None
    assert c.local_ns(5, fallback_ns=42) == 42  # stamped on arrival
    # messages stamped remotely at r arrive 3, 1 and 2 ms later: the bound is the fastest
    for r, delay in ((1_000_000, 3_000_000), (2_000_000, 1_000_000), (3_000_000, 2_000_000)):
        c.arrival(r, r + OFFSET + delay)
    assert c.source == BOOT_TIME and c.offset_ns == OFFSET + 1_000_000
    assert c.uncertainty_ns is None


def test_timesync_takes_the_shortest_round_trip_and_beats_the_bound():
    c = ClockOffset()
    c.arrival(0, OFFSET + 500_000)
    # symmetric 100 us each way: exact; a queued answer (10 ms back) is off by 5 ms and loses
    ts1 = OFFSET + 10_000_000_000  # local: the remote clock at 10 s
    assert c.timesync(ts1, ts1 + 100_000 - OFFSET, ts1 + 200_000)
    assert c.timesync(ts1 + 1_000_000_000, ts1 + 1_000_000_000 + 100_000 - OFFSET,
                      ts1 + 1_000_000_000 + 10_200_000)
    assert c.source == TIMESYNC and c.offset_ns == OFFSET
    assert c.uncertainty_ns == 100_000
    assert c.local_ns(7, fallback_ns=0) == 7 + OFFSET
    # an answer from the past, one too slow, an unset clock: not used
    assert not c.timesync(ts1, 1, ts1 - 1)
    assert not c.timesync(ts1, 1, ts1 + 60_000_000)
    assert not c.timesync(ts1, 0, ts1 + 100)
