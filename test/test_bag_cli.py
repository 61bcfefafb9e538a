"""``fts-bag info`` and ``fts-bag recover``: torn bags cut at every kind of place, a live flight
whose recorder is SIGKILLed, and what the ``mcap`` library and rosbags make of the result.

The cut tests take an intact bag of many small chunks and cut a copy at chosen offsets. What
must survive is known from the intact file alone, through the ``mcap`` library's own records:
the chunk index gives each chunk's extent, the library's ``breakup_chunk`` its messages. A cut
keeps exactly the chunks that end at or before it; the bytes dropped are those after the last
whole record (chunk, message index, metadata) before the cut.
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from fts_aerial.bag.cli import main as fts_bag
from fts_aerial.bag.info import bag_info
from fts_aerial.bag.reader import BagReader
from fts_aerial.bag.recover import default_out, recover
from fts_aerial.bag.scan import RecordWalk, WalkEnd
from fts_aerial.bag.writer import BagWriter
from fts_aerial.topics import LATCHED, RELIABLE, SENSOR_DATA
from msg_adapters import cdr

from conftest import PARAMS, ROOT

T0 = 1_733_000_000_000_000_000  # 2024-11-30T20:53:20Z [ns]
MS = 1_000_000
# (topic, type, QoS, period [ns], count)
STREAMS = [('/test/pose', 'geometry_msgs/msg/PoseStamped', SENSOR_DATA, 10 * MS, 400),
           ('/test/vec', 'geometry_msgs/msg/Vector3Stamped', RELIABLE, 100 * MS, 40),
           ('/test/goal', 'geometry_msgs/msg/PointStamped', LATCHED, 0, 1)]


def _payload(type_name: str, stamp: int, k: int) -> bytes:
    if type_name.endswith('PoseStamped'):
        return cdr.pose_cdr(stamp, [0.01 * k, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0])
    # PointStamped has Vector3Stamped's layout: a header and three float64
    return cdr.vector3_cdr(stamp, 'world', [float(k), 0.0, 1.5])


def _write_bag(path: Path, chunk_size: int = 2048) -> dict[str, int]:
    """A bag of the STREAMS in time order, with many chunks; counts per topic."""
    messages = []
    for topic, type_name, _, period, count in STREAMS:
        for k in range(count):
            stamp = T0 + k * period
            messages.append((stamp, topic, _payload(type_name, stamp, k)))
    messages.sort(key=lambda m: m[0])
    with BagWriter(path, chunk_size=chunk_size) as w:
        for topic, type_name, qos, _, _ in STREAMS:
            w.add_topic(topic, type_name, qos)
        for stamp, topic, data in messages:
            w.write(topic, data, stamp, stamp - MS)
        w.add_metadata('fts_aerial', {'source': 'test', 'runs': 1})
    return {topic: count for topic, _, _, _, count in STREAMS}


@pytest.fixture(scope='module')
def intact(tmp_path_factory):
    path = tmp_path_factory.mktemp('bags') / 'intact.mcap'
    counts = _write_bag(path)
    return path, counts


def _layout(path: Path):
    """From the intact file through the mcap library: per chunk (start, end, messages), the
    ends of every record of the data section before DataEnd, and the end of DataEnd."""
    data = path.read_bytes()
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    chunks, ends = [], set()
    for ci in summary.chunk_indexes:
        start, end = ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length
        record = next(StreamReader(io.BytesIO(data[start:end]), skip_magic=True,
                                   emit_chunks=True).records)
        assert isinstance(record, Chunk)
        messages = [r for r in breakup_chunk(record, validate_crc=True)
                    if isinstance(r, Message)]
        chunks.append((start, end, messages))
        ends.add(end)
        starts = sorted(ci.message_index_offsets.values())
        index_end = end + ci.message_index_length
        ends.update(starts[1:] + [index_end])
    for mi in summary.metadata_indexes:
        ends.add(mi.offset + mi.length)
    first = min(c[0] for c in chunks)
    ends.add(first)  # the header (and nothing else) precedes the first chunk
    data_end = max(ends) + 13  # the DataEnd record (opcode, length, CRC) follows
    return chunks, sorted(ends), first, data_end


def _cut(src: Path, at: int, dst: Path) -> Path:
    dst.write_bytes(src.read_bytes()[:at])
    return dst


def _messages(reader_path):
    """Every message our reader (fts-analyze's) reads: (topic, log, publish, bytes)."""
    with BagReader(reader_path) as bag:
        return Counter((m.topic, m.log_time_ns, m.publish_time_ns, m.data)
                       for m in bag.messages(decode=False))


def _seeking(path: Path):
    """Every message through the mcap library's indexed (seeking) reader."""
    with open(path, 'rb') as f:
        return Counter((ch.topic, m.log_time, m.publish_time, m.data)
                       for _, ch, m in make_reader(f).iter_messages(log_time_order=True))


def _rosbags(bag_dir: Path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag_dir) as bag:
        got = Counter()
        for con, log_time, raw in bag.messages():
            store.deserialize_cdr(raw, con.msgtype)  # raises on a malformed payload
            got[(con.topic, log_time, bytes(raw))] += 1
        counts = {c.topic: c.msgcount for c in bag.connections}
        return got, counts, bag.message_count, bag.duration, bag.start_time


def _yaml_counts(info):
    return {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']}


def test_info_of_an_intact_bag_is_the_closed_form(intact):
    path, counts = intact
    info = bag_info(path)
    assert not info.torn and info.state == 'finalised; counted from the summary'
    assert info.message_count == sum(counts.values())
    assert info.start_ns == T0 and info.end_ns == T0 + 399 * 10 * MS
    assert info.duration_ns == 3_990_000_000
    topics = {t.name: t for t in info.topics}
    assert {n: t.count for n, t in topics.items()} == counts
    assert topics['/test/pose'].rate_hz == pytest.approx(100.0, rel=1e-12)
    assert topics['/test/vec'].rate_hz == pytest.approx(10.0, rel=1e-12)
    assert topics['/test/goal'].rate_hz is None
    assert topics['/test/pose'].qos == ({'reliability': 'best_effort', 'durability': 'volatile',
                                         'history': 'keep_last', 'depth': 5},)
    assert topics['/test/goal'].qos[0]['durability'] == 'transient_local'
    assert topics['/test/vec'].type_name == 'geometry_msgs/msg/Vector3Stamped'
    assert all(t.serialization_format == 'cdr' for t in info.topics)
    assert info.ros_distro == 'jazzy'


def test_info_text_and_json(intact, capsys):
    path, counts = intact
    assert fts_bag(['info', str(path)]) == 0
    text = capsys.readouterr().out
    assert 'Files:             intact.mcap (finalised)' in text
    assert f'Messages:          {sum(counts.values())}' in text
    assert 'Start:             2024-11-30T20:53:20.000000000Z (1733000000000000000 ns)' in text
    assert 'Duration:          3.990000000 s' in text
    assert ('Topic: /test/pose | Type: geometry_msgs/msg/PoseStamped | Count: 400 | '
            'Rate: 100 Hz | Serialization Format: cdr | '
            'QoS: best_effort, volatile, keep_last, depth 5') in text
    assert fts_bag(['info', '--json', str(path)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data['message_count'] == sum(counts.values()) and data['torn'] is False
    assert {t['name']: t['count'] for t in data['topics']} == counts
    assert data['start'] == {'ns': T0, 'iso': '2024-11-30T20:53:20.000000000Z'}


def test_cut_anywhere_keeps_exactly_the_whole_chunks(intact, tmp_path):
    """Cuts inside chunks, inside message indexes, on record boundaries, in the summary."""
    path, _ = intact
    chunks, ends, first, data_end = _layout(path)
    assert len(chunks) >= 10
    size = path.stat().st_size
    cuts = sorted({first + 5, chunks[0][0] + 9, chunks[0][1], chunks[0][1] + 3,
                   chunks[3][0] + (chunks[3][1] - chunks[3][0]) // 2, chunks[5][1] + 1,
                   chunks[-1][1] - 1, data_end - 1, data_end, data_end + 20, size - 1})
    for at in cuts:
        torn = _cut(path, at, tmp_path / f'cut{at}.mcap')
        kept = Counter()
        for _, end, messages in chunks:
            if end <= at:
                kept.update((m.channel_id, m.log_time, m.data) for m in messages)
        intact_end = max(e for e in ends if e <= at)
        walk = RecordWalk(torn)
        walked = Counter((r.channel_id, r.log_time, r.data) for r in walk
                         if isinstance(r, Message))
        assert walked == kept, at
        if at >= data_end:  # the data section and its DataEnd whole: only the summary is cut
            assert walk.end == WalkEnd.DATA_END and walk.dropped_bytes == 0, at
        else:
            assert walk.intact_end == intact_end, at
            assert walk.dropped_bytes == at - intact_end, at
            assert walk.end == (WalkEnd.EOF if at == intact_end else WalkEnd.TORN), at
        # our reader (fts-analyze's) reads the same, info counts it, recover keeps it all
        ours = _messages(torn)
        assert sum(ours.values()) == sum(kept.values()), at
        info = bag_info(torn)
        assert info.torn and info.state.startswith('torn: no summary section; counted by '
                                                   'scanning'), at
        assert info.message_count == sum(ours.values()), at
        result = recover(torn, tmp_path / f'cut{at}_recovered')
        assert result.messages == sum(ours.values()), at
        assert _seeking(result.files[0].out) == ours, at


def test_recovered_bag_is_the_rosbag2_layout(intact, tmp_path):
    path, _ = intact
    chunks, _, _, _ = _layout(path)
    torn = _cut(path, chunks[6][1] + 7, tmp_path / 'torn.mcap')
    with open(torn, 'rb') as f, pytest.raises(McapError):
        list(make_reader(f).iter_messages())
    ours = _messages(torn)
    assert fts_bag(['recover', str(torn)]) == 0
    out = tmp_path / 'torn_recovered'
    assert default_out(torn) == out
    mcap_file = out / 'torn_recovered_0.mcap'
    assert sorted(p.name for p in out.iterdir()) == ['metadata.yaml', mcap_file.name]
    assert _seeking(mcap_file) == ours
    with open(path, 'rb') as f:
        src = make_reader(f).get_summary()
    with open(mcap_file, 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    # chunked with indexes, statistics, the same schemas and channels
    assert summary.statistics.message_count == sum(ours.values())
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) >= 1
    assert all(ci.message_index_offsets for ci in summary.chunk_indexes)
    kinds = {type(r).__name__ for r in StreamReader(str(mcap_file), emit_chunks=True).records}
    assert kinds >= {'Header', 'Chunk', 'MessageIndex', 'Metadata', 'DataEnd', 'Schema',
                     'Channel', 'ChunkIndex', 'MetadataIndex', 'Statistics', 'SummaryOffset',
                     'Footer'}, kinds
    assert {(s.id, s.name, s.encoding, s.data) for s in summary.schemas.values()} == \
        {(s.id, s.name, s.encoding, s.data) for s in src.schemas.values()}
    assert {(c.id, c.topic, c.message_encoding, c.schema_id, tuple(c.metadata.items()))
            for c in summary.channels.values()} == \
        {(c.id, c.topic, c.message_encoding, c.schema_id, tuple(c.metadata.items()))
         for c in src.channels.values()}
    # metadata.yaml and the rosbag2 record: counts and duration of what was recovered
    on_disk = yaml.safe_load((out / 'metadata.yaml').read_text())
    assert yaml.safe_load(meta['rosbag2']['serialized_metadata'])[
        'rosbag2_bagfile_information']['message_count'] == sum(ours.values())
    info = on_disk['rosbag2_bagfile_information']
    per_topic = Counter(t for t, _, _, _ in ours.elements())
    assert {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']} == {
        t: per_topic.get(t, 0) for t, _, _, _, _ in STREAMS}
    stamps = [log for _, log, _, _ in ours]
    assert info['starting_time']['nanoseconds_since_epoch'] == min(stamps)
    assert info['duration']['nanoseconds'] == max(stamps) - min(stamps)
    assert info['relative_file_paths'] == [mcap_file.name]
    assert info['custom_data']['dropped_bytes'] == '7'
    # rosbags reads the directory: every message, the counts of metadata.yaml
    got, counts, total, duration, start = _rosbags(out)
    expected: Counter = Counter()
    for (t, log, _, data), n in ours.items():  # rosbags gives no publish time
        expected[(t, log, data)] += n
    assert got == expected
    assert total == sum(ours.values()) and counts == _yaml_counts(info)
    assert start == min(stamps) and duration == max(stamps) - min(stamps) + 1
    # our reader opens the directory too, and fts-bag info describes it
    assert _messages(out) == ours
    again = bag_info(out)
    assert not again.torn and again.message_count == sum(ours.values())


def test_recovering_an_intact_bag_changes_nothing(intact, tmp_path):
    path, counts = intact
    result = recover(path, tmp_path / 'copy')
    assert result.dropped_bytes == 0 and result.files[0].end == WalkEnd.DATA_END
    assert _seeking(result.files[0].out) == _seeking(path)
    with BagReader(tmp_path / 'copy') as bag:
        assert bag.metadata('fts_aerial') == {'source': 'test', 'runs': 1}
        assert bag.message_counts() == counts


def test_a_corrupt_chunk_ends_what_is_kept(intact, tmp_path):
    """A flipped byte inside chunk 4: its CRC fails; chunks 0-3 are kept, the rest dropped."""
    path, _ = intact
    chunks, _, _, _ = _layout(path)
    data = bytearray(path.read_bytes())
    start, end, _ = chunks[4]
    data[(start + end) // 2] ^= 0xFF
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    walk = RecordWalk(bad)
    n = sum(1 for r in walk if isinstance(r, Message))
    assert walk.end == WalkEnd.CORRUPT and walk.intact_end == start
    assert n == sum(len(m) for _, _, m in chunks[:4])
    assert 'CHUNK record at' in walk.detail
    assert recover(bad, tmp_path / 'bad_recovered').messages == n


def _run_cli(*args):
    proc = subprocess.run([sys.executable, '-m', 'fts_aerial.bag.cli', *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    return proc.returncode, proc.stdout, proc.stderr


def test_bad_input_is_one_line_and_exit_2(intact, tmp_path):
    path, _ = intact
    text = tmp_path / 'notes.txt'
    text.write_text('not a bag\n')
    empty = tmp_path / 'empty'
    empty.mkdir()
    bad_yaml = tmp_path / 'badyaml'
    bad_yaml.mkdir()
    (bad_yaml / 'metadata.yaml').write_text('rosbag2_bagfile_information: {storage_identifier:'
                                            ' sqlite3, relative_file_paths: [a.db3]}\n')
    exists = tmp_path / 'exists'
    exists.mkdir()
    cases = [(['info', str(tmp_path / 'missing.mcap')], 'no such file or directory'),
             (['info', str(text)], 'not an MCAP file'),
             (['info', str(empty)], 'not a bag: no metadata.yaml and no .mcap file'),
             (['info', str(bad_yaml)], "storage_identifier is 'sqlite3'"),
             (['recover', str(text)], 'not an MCAP file'),
             (['recover', str(path), '-o', str(exists)], 'already exists')]
    for args, why in cases:
        code, out, err = _run_cli(*args)
        assert code == 2, (args, out, err)
        assert len(err.strip().splitlines()) == 1 and why in err, (args, err)
        assert err.startswith('fts-bag: ') and out == '', (args, out)
    assert list(exists.iterdir()) == []
    assert not any(p.name.startswith('.exists') for p in tmp_path.iterdir())


def test_info_of_an_fts_sim_bag_has_its_rates(tmp_path):
    from fts_aerial.sim.cli import main as fts_sim
    from fts_aerial.core.scenario import load_scenario
    scenario = load_scenario(PARAMS / 'hover_blade_damage.yaml')
    path = tmp_path / 'hover.mcap'
    assert fts_sim(['hover_blade_damage', '--duration', '2', '--mcap', str(path),
                    '--quiet']) == 0
    info = bag_info(path)
    topics = {t.name: t for t in info.topics}
    with BagReader(path) as bag:
        assert {n: t.count for n, t in topics.items()} == bag.message_counts()
    assert topics['/mocap/quad/pose'].rate_hz == pytest.approx(scenario.mocap.rate_hz)
    assert topics['/fts/cmd'].rate_hz == pytest.approx(scenario.gains.rate_hz)


# live: a flight whose recorder is killed --------------------------------------------------------

def _wait_bag(bag: Path, seconds: float) -> None:
    """Until the recorder has flushed ``seconds`` of commands and poses to ``bag``."""
    from live_helpers import wait_for

    def spans() -> bool:
        try:
            info = bag_info(bag)
        except Exception:  # noqa: BLE001 -- not written yet
            return False
        topics = {t.name: t for t in info.topics}
        return all(name in topics and topics[name].first_ns is not None
                   and topics[name].last_ns - topics[name].first_ns > seconds * 1e9
                   for name in ('/fts/cmd', '/mocap/quad/pose'))
    wait_for(spans, 120, f'{seconds} s of flight in the bag', step=0.2)


@pytest.mark.stall_tolerance(1.0, why="the torn bag's rates: half the nominal over the flight")
@pytest.mark.live
def test_sigkilled_recorder_mid_flight_is_recovered(tmp_path):
    from fts_aerial.core.scenario import load_scenario
    from live_helpers import Bringup, fresh_domain
    scenario = load_scenario(PARAMS / 'hover_blade_damage.yaml')
    run = Bringup(['--scenario', 'hover_blade_damage', '--duration', '25'], fresh_domain(),
                  tmp_path / 'live')
    bag = tmp_path / 'live' / 'run.mcap'
    try:
        run.wait_up(timeout=120)
        _wait_bag(bag, 4.0)
        os.kill(run.pid_of('recorder'), signal.SIGKILL)
    finally:
        run.stop(timeout=60)  # the flight ends without its recorder
    # the mcap library's indexed reader and rosbags fail on the torn end
    with open(bag, 'rb') as f, pytest.raises(McapError):
        list(make_reader(f).iter_messages())
    from rosbags.rosbag2 import Reader, ReaderError
    with pytest.raises(ReaderError, match='magic'):
        with Reader(bag):
            pass
    ours = _messages(bag)
    with BagReader(bag) as reader:
        assert not reader.finalised
        counts = reader.message_counts()
    assert counts['/fts/cmd'] > 200 and counts['/mocap/quad/pose'] > 200
    # fts-bag info on the torn bag counts what our reader sees; rates near the nominal ones
    torn = bag_info(bag)
    assert torn.torn and 'torn: no summary section; counted by scanning' in torn.state
    topics = {t.name: t for t in torn.topics}
    assert {n: t.count for n, t in topics.items() if t.count} == \
        {n: c for n, c in counts.items() if c}
    for name, nominal in (('/mocap/quad/pose', scenario.mocap.rate_hz),
                          ('/fts/cmd', scenario.gains.rate_hz)):
        assert 0.5 * nominal < topics[name].rate_hz < 1.2 * nominal, (name, topics[name])
    # recover; then the seeking reader and rosbags read everything our reader read
    code, out, err = _run_cli('recover', str(run.run_dir))
    assert code == 0, err
    assert f'recovered {sum(ours.values())} messages' in out, out
    rec_dir = tmp_path / 'live_recovered'
    rec_file = rec_dir / 'live_recovered_0.mcap'
    assert _seeking(rec_file) == ours
    got, rb_counts, total, _, _ = _rosbags(rec_dir)
    expected: Counter = Counter()
    for (t, log, _, data), n in ours.items():  # rosbags gives no publish time
        expected[(t, log, data)] += n
    assert got == expected
    assert total == sum(ours.values())
    assert {t: n for t, n in rb_counts.items() if n} == {n: c for n, c in counts.items() if c}
    again = bag_info(rec_dir)
    assert not again.torn and again.message_count == sum(ours.values())
    assert {t.name: t.qos for t in again.topics} == {t.name: t.qos for t in torn.topics}
    code, out, err = _run_cli('info', str(rec_dir))
    assert code == 0 and 'finalised; counted from the summary' in out, (out, err)
