"""fts-campaign end to end on the local engine: rows, chunks, resume, Ctrl-C, summary, errors.

Small campaigns: the first runs (``--limit``) of the built-in damage envelope shortened to 8 s
flights (``envelope_short``, written by :func:`short_spec`). The campaign is flown by
subprocesses of ``python -m fts_aerial.campaign.cli`` as a user would; a kill or a Ctrl-C hits
the whole process group (driver and workers), as a terminal's would. They fly with the scalar
kernel (``--scalar``): the machinery under test (chunks, pool, store) is the same for both, and
the scalar runs are slow enough for a kill to land between chunks;
``test_campaign_kernel.py`` flies the compiled kernel.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from conftest import ROOT

NAME = 'envelope_short'
LIMIT = 12
DEADLINE_S = 240.0
SPEC = ''  # the short campaign file, set by the module's first fixture


def short_spec(folder: Path) -> str:
    """The built-in damage envelope with 8 s flights, as a campaign file in ``folder``.

    Its runs go straight to the mixer (the envelope's PX4 attitude loop left out): these tests
    hold the engines, the store and the kernel to each other, and the scalar runner flies the
    direct chain in half the time.
    """
    text = (ROOT / 'params' / 'campaigns' / 'damage_envelope.yaml').read_text()
    for old, new in (('name: damage_envelope', f'name: {NAME}'),
                     ('duration_s: 20.0', 'duration_s: 8.0'),
                     (', ../attitude_loop_px4.yaml]', ']'),
                     ('../flight_blade_damage.yaml', str(ROOT / 'params' /
                                                         'flight_blade_damage.yaml')),
                     ('../mocap_noise_lab.yaml', str(ROOT / 'params' / 'mocap_noise_lab.yaml'))):
        assert old in text, f'damage_envelope.yaml has no {old!r} any more'
        text = text.replace(old, new)
    path = folder / f'{NAME}.yaml'
    path.write_text(text)
    return str(path)


@pytest.fixture(scope='module', autouse=True)
def _spec(tmp_path_factory):
    global SPEC
    SPEC = short_spec(tmp_path_factory.mktemp('spec'))
    yield SPEC


def _cmd(*args: str) -> list[str]:
    return [sys.executable, '-m', 'fts_aerial.campaign.cli', *args, '--scalar']


def _run(*args: str, timeout: float = DEADLINE_S) -> subprocess.CompletedProcess:
    return subprocess.run(_cmd(*args), cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def _rows(out: Path) -> list[dict]:
    from fts_aerial.campaign.store import read_rows
    return read_rows(out / 'runs.parquet')


def _same_value(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def assert_same_rows(got: list[dict], want: list[dict]) -> None:
    """Equal rows, in the same order, but for the wall time each took."""
    assert [r['run_id'] for r in got] == [r['run_id'] for r in want]
    for g, w in zip(got, want):
        assert list(g) == list(w)
        diff = {k: (g[k], w[k]) for k in g if k != 'wall_s' and not _same_value(g[k], w[k])}
        assert not diff, f"{g['run_id']}: {diff}"


def _chunk_files(out: Path) -> list[Path]:
    return sorted((out / 'chunks').glob('[0-9]*.parquet'))


def _start(out: Path, *args: str, limit: int = LIMIT) -> subprocess.Popen:
    """A campaign in its own process group (so a signal reaches its workers too)."""
    return subprocess.Popen(_cmd(SPEC, '--out', str(out), '--limit', str(limit), *args),
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def _wait_for_chunks(out: Path, proc: subprocess.Popen, count: int = 1) -> None:
    deadline = time.monotonic() + DEADLINE_S
    while len(_chunk_files(out)) < count:
        assert proc.poll() is None, f'the campaign ended early: {proc.communicate()}'
        assert time.monotonic() < deadline, 'no chunk was saved in time'
        time.sleep(0.05)


@pytest.fixture(scope='module')
def campaign(_spec):
    from fts_aerial.campaign.spec import load_campaign
    return load_campaign(_spec)


@pytest.fixture(scope='module')
def clean(tmp_path_factory, _spec):
    """A clean local run of the first LIMIT runs: (folder, stderr)."""
    out = tmp_path_factory.mktemp('clean') / 'campaign'
    proc = _run(SPEC, '--out', str(out), '--limit', str(LIMIT), '--workers', '2')
    assert proc.returncode == 0, proc.stderr
    return out, proc.stderr


def test_local_run_rows_in_index_order(clean, campaign):
    from fts_aerial.campaign.rows import ROW_KEYS
    out, _ = clean
    rows = _rows(out)
    assert [r['run_id'] for r in rows] == [r.run_id for r in campaign.runs[:LIMIT]]
    assert tuple(rows[0]) == tuple(ROW_KEYS)
    # chunks of 4 by run index, each saved once
    from fts_aerial.campaign.store import CHUNK_RUNS
    names = [p.name for p in _chunk_files(out)]
    assert names == [f'{k:07d}-{min(k + CHUNK_RUNS, LIMIT) - 1:07d}.parquet'
                     for k in range(0, LIMIT, CHUNK_RUNS)]
    assert not list((out / 'chunks').glob('.tmp-*'))


def test_engine_rows_are_the_pure_function(clean, campaign):
    """A row from the pool equals the same run flown in this process."""
    from fts_aerial.campaign.rows import fly
    out, _ = clean
    run = campaign.runs[LIMIT - 1]
    assert_same_rows([_rows(out)[-1]], [fly(campaign, run)])


def test_summary_keys_and_totals(clean, campaign):
    from fts_aerial.campaign.summary import SUMMARY_KEYS
    out, stderr = clean
    summary = json.loads((out / 'summary.json').read_text())
    assert tuple(summary) == SUMMARY_KEYS
    assert summary['campaign'] == NAME and summary['runs'] == LIMIT
    assert summary['engine'] == 'local' and summary['workers'] == 2
    assert summary['kernel'] == 'scalar'
    assert summary['attitude_chain'] == "direct: the controller's thrust and torque straight " \
        'to the mixer'  # short_spec leaves the PX4 loop out
    assert summary['world'] == 'world: ideal (the model (1)-(8))'
    assert "controller to rotors: direct: the controller's thrust" in stderr
    durations = [campaign.scenario(r).duration_s for r in campaign.runs[:LIMIT]]
    assert summary['scenario_seconds'] == pytest.approx(sum(durations))
    assert summary['throughput_scenario_s_per_s'] == pytest.approx(
        summary['scenario_seconds'] / summary['wall_s'])
    rows = _rows(out)
    for case, by_controller in summary['cases'].items():
        for controller, entry in by_controller.items():
            group = [r for r in rows if r['case'] == case and r['controller'] == controller]
            assert entry['runs'] == len(group)
            assert entry['recovered_fraction'] == pytest.approx(
                sum(r['recovered'] for r in group) / len(group))
            values = sorted(r['min_altitude_m'] for r in group)
            assert entry['median']['min_altitude_m'] == pytest.approx(
                (values[(len(values) - 1) // 2] + values[len(values) // 2]) / 2)
    assert sum(e['runs'] for c in summary['cases'].values() for e in c.values()) == LIMIT
    # not a terminal: a line every 10 %, the last at 100 %
    lines = [line for line in stderr.splitlines() if ' % (' in line]
    assert 1 <= len(lines) <= 10 and lines[-1].startswith(f'{NAME}: 100 %')
    assert (out / 'recovery_vs_damage.png').stat().st_size > 0


def _group_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


def test_resume_after_a_kill_loses_nothing_and_repeats_nothing(clean, tmp_path):
    out = tmp_path / 'killed'
    # twice the clean run's runs: six chunks of four, so that the kill comes mid-way even when
    # this process is held up for seconds on a busy machine
    proc = _start(out, '--workers', '1', '--quiet', limit=2 * LIMIT)
    try:
        _wait_for_chunks(out, proc)
        proc.kill()  # the driver alone, as the OOM killer would: its workers follow it
        proc.wait()  # reaped (the workers' pipes to our stdout and stderr may still be open)
        deadline = time.monotonic() + 30.0
        while not _group_gone(proc.pid):
            assert time.monotonic() < deadline, 'the workers outlived their killed driver'
            time.sleep(0.05)
        proc.communicate()
    finally:
        if not _group_gone(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    saved = {p.name: p.read_bytes() for p in _chunk_files(out)}
    assert 1 <= len(saved) < LIMIT, 'the kill came after the campaign had finished'
    assert not (out / 'runs.parquet').exists()
    # what a kill during a write or a broken disk leave behind: ignored, those runs fly again
    # (the last chunk's: with one worker the chunks are saved in order, and not all were)
    (out / 'chunks' / '.tmp-0123-0000020-0000023.parquet').write_bytes(b'PAR1 half a file')
    (out / 'chunks' / '0000020-0000023.parquet').write_bytes(b'PAR1 torn')
    again = _run(SPEC, '--out', str(out), '--limit', str(2 * LIMIT), '--resume')
    assert again.returncode == 0, again.stderr
    assert 'ignored the unfinished file' in again.stderr
    rows = _rows(out)
    assert_same_rows(rows[:LIMIT], _rows(clean[0]))
    for name, data in saved.items():  # the chunks saved before the kill were not flown again
        assert (out / 'chunks' / name).read_bytes() == data
    from fts_aerial.campaign.store import read_rows
    ids = [row['run_id'] for p in _chunk_files(out) for row in read_rows(p)]
    assert sorted(ids) == sorted(r['run_id'] for r in rows) and len(ids) == 2 * LIMIT  # once


def test_ctrl_c_saves_finished_chunks_then_resume_continues(clean, tmp_path):
    # twice the clean run's runs, six chunks of four, so that the interrupt comes mid-way even
    # when this process is held up for seconds on a busy machine (12 runs took 4 s on two
    # workers: a first test run saw the first chunk only after the campaign had ended)
    out = tmp_path / 'interrupted'
    proc = _start(out, '--workers', '1', limit=2 * LIMIT)
    try:
        _wait_for_chunks(out, proc)
        assert proc.poll() is None, 'the campaign ended before the interrupt'
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130, stderr
    message = stderr.strip().splitlines()[-1]
    assert '--resume' in message and 'interrupted' in message
    assert _chunk_files(out) and not list((out / 'chunks').glob('.tmp-*'))
    assert len(_chunk_files(out)) < 2 * LIMIT // 4, 'every chunk was saved: no interrupt'
    again = _run(SPEC, '--out', str(out), '--limit', str(2 * LIMIT), '--resume', '--quiet')
    assert again.returncode == 0 and again.stderr == '', again.stderr
    rows = _rows(out)
    assert len({r['run_id'] for r in rows}) == len(rows) == 2 * LIMIT  # none lost, none twice
    assert_same_rows(rows[:LIMIT], _rows(clean[0]))


def test_a_folder_of_results_is_not_overwritten(clean, tmp_path):
    out, _ = clean
    proc = _run(SPEC, '--out', str(out), '--limit', str(LIMIT))
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and '--resume' in proc.stderr
    other = _run('paper_experiment', '--out', str(out), '--limit', '1', '--resume')
    assert other.returncode == 2
    assert len(other.stderr.strip().splitlines()) == 1 and 'another campaign' in other.stderr
    # the same campaign, complete: a resume flies nothing and rewrites the same rows
    before = _rows(out)
    resumed = _run(SPEC, '--out', str(out), '--limit', str(LIMIT), '--resume')
    assert resumed.returncode == 0, resumed.stderr
    assert f'{LIMIT} already in' in resumed.stderr
    assert_same_rows(_rows(out), before)


@pytest.mark.parametrize('args, words', [
    (('no_such_campaign',), 'no_such_campaign'),
    (('{bad}.yaml',), '{bad}.yaml'),
    (('SPEC', '--limit', '0'), '--limit'),
    (('SPEC', '--workers', '0'), '--workers'),
    (('SPEC', '--scheduler', 'localhost:8786'), 'tcp://'),
    (('SPEC', '--limit', 'many'), '--limit'),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, words):
    bad = tmp_path / '{bad}.yaml'
    args = tuple(SPEC if a == 'SPEC' else str(bad) if a == bad.name else a for a in args)
    if args[0] == str(bad):
        bad.write_text('/**:\n  ros__parameters:\n    campaign: [unclosed\n')
    proc = _run(*args, '--out', str(tmp_path / 'out'))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('fts-campaign: '), proc.stderr
    assert words.split('/')[-1] in lines[0]
    assert not (tmp_path / 'out' / 'chunks').exists()


# ---- the engine and the store, without flights --------------------------------------------


@dataclass(frozen=True)
class FakeRun:
    run_id: str
    index: int
    case: str = 'c'
    controller: str = 'proposed'
    seed: int = 0
    params: dict = field(default_factory=dict)


@dataclass(frozen=True)
class FakeCampaign:
    name: str
    source: str
    runs: tuple
    marker_dir: str


def die_once_task(campaign, runs):
    """A task whose worker dies the first time it flies chunk 1 (mid-chunk)."""
    marker = Path(campaign.marker_dir) / f'started-{runs[0].index}'
    first = not marker.exists()
    marker.touch()
    if runs[0].index == 4 and first:
        os.kill(os.getpid(), signal.SIGKILL)
    return [{'run_id': r.run_id, 'value': r.index * 0.5} for r in runs]


def test_local_engine_flies_again_a_chunk_whose_worker_died(tmp_path):
    from fts_aerial.campaign.engine import LocalEngine, chunk_runs
    from fts_aerial.campaign.store import ResultStore
    runs = tuple(FakeRun(f'r{i:02d}', i) for i in range(10))
    campaign = FakeCampaign('fake', 'test', runs, str(tmp_path))
    store = ResultStore(tmp_path / 'out').open(campaign, columns=('run_id', 'value'),
                                               resume=False)
    seen: list[int] = []

    def persist(chunk, rows):
        seen.append(chunk.number)
        store.save_chunk(rows)

    engine = LocalEngine(2, task=die_once_task)
    engine.run(campaign, chunk_runs(runs, 4), persist)
    assert sorted(seen) == [0, 1, 2] and engine.restarts >= 1
    assert store.rows() == [{'run_id': r.run_id, 'value': r.index * 0.5} for r in runs]


def test_chunks_are_fixed_by_run_index():
    from fts_aerial.campaign.engine import chunk_runs
    runs = [FakeRun(f'r{i}', i) for i in range(11)]
    assert [[r.index for r in c.runs] for c in chunk_runs(runs, 4)] == \
        [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10]]
    missing = [runs[i] for i in (2, 9, 5)]  # a resume: the others are saved
    assert [(c.number, [r.index for r in c.runs]) for c in chunk_runs(missing, 4)] == \
        [(0, [2]), (1, [5]), (2, [9])]


def test_summary_table_ii_and_damage_envelope():
    from fts_aerial.campaign.summary import TABLE_II, summarize

    class Campaign:
        def __init__(self, name, runs):
            from types import SimpleNamespace
            from fts_aerial.core.effects import WorldEffects
            self.name, self.runs = name, runs
            self.base = SimpleNamespace(attitude_loop=None, effects=WorldEffects())

    def row(case, controller, seed, d1, d2, recovered, e_z=0.01):
        return {'run_id': f'{case}/{controller}/{d1}/{d2}/s{seed}', 'case': case,
                'controller': controller, 'seed': seed, 'damage_fraction_1': d1,
                'damage_fraction_2': d2, 'steady_state_error_m_z': e_z,
                'rise_time_s_z': float('nan'), 'recovered': recovered,
                'recovered_alt_mae': True, 'diverged': not recovered, 'wall_s': 1.0}

    rows = [row('one', 'proposed', s, d, 0.0, d <= 0.2 or (d == 0.4 and s == 0))
            for d in (0.0, 0.1, 0.2, 0.3, 0.4) for s in (0, 1)]
    runs = [FakeRun(r['run_id'], i, params={'damage_fraction_1': 0.0, 'damage_fraction_2': 0.0})
            for i, r in enumerate(rows)]
    summary = summarize(Campaign('grid', runs), rows, scenario_s=200.0, wall_s=4.0,
                        engine='local', workers=2)
    entry = summary['cases']['one']['proposed']
    assert entry['max_damage_recovered_every_seed'] == pytest.approx(0.2)
    assert entry['recovered_fraction'] == pytest.approx(7 / 10)
    assert entry['median']['rise_time_s_z'] is None  # never defined
    assert 'damage_fraction_1' not in entry['median'] and 'table_ii' not in entry
    assert summary['throughput_scenario_s_per_s'] == pytest.approx(50.0)

    paper = [row('fig7d_one', c, s, 0.157, 0.0, True, e_z=0.01 * (s + 1))
             for c in ('proposed', 'pd_ftdo', 'ec') for s in range(4)]
    summary = summarize(Campaign('paper_experiment', runs), paper, scenario_s=1.0, wall_s=1.0,
                        engine='dask', workers=3)
    table = summary['cases']['fig7d_one']['ec']['table_ii']
    assert table['steady_state_error_m_z'] == {'paper': 0.4956, 'median': pytest.approx(0.025)}
    assert summary['cases']['fig7d_one']['proposed']['table_ii']['max_swing_deg_y']['paper'] \
        == TABLE_II['proposed']['max_swing_deg_y'] == 10.0986
    assert TABLE_II['pd_ftdo']['max_swing_deg_x'] == 14.8995


def test_figures_of_a_two_rotor_grid_and_of_the_paper_campaign(tmp_path):
    from fts_aerial.campaign.figures import write_figures
    from fts_aerial.campaign.summary import TABLE_II

    def row(case, controller, d1, d2, seed):
        return {'run_id': f'{case}/{controller}/{d1}/{d2}/{seed}', 'case': case,
                'controller': controller, 'seed': seed, 'damage_fraction_1': d1,
                'damage_fraction_2': d2, 'recovered': d1 + d2 < 0.3 + 0.1 * seed}

    grid = [row('two_adjacent', c, a / 10, b / 10, s) for c in TABLE_II
            for a in range(4) for b in range(4) for s in range(2)]
    made = write_figures('grid', grid, {'cases': {}}, tmp_path)
    assert [p.name for p in made] == ['recovery_vs_damage.png', 'survivability_two_adjacent.png']
    stats = {k: 0.01 for k in TABLE_II['proposed']}
    summary = {'cases': {'fig7d_one': {c: {'runs': 20, 'median': stats, 'p95': stats}
                                       for c in TABLE_II}}}
    made = write_figures('paper_experiment', [row('fig7d_one', c, 0.16, 0.0, 0)
                                              for c in TABLE_II], summary, tmp_path)
    assert [p.name for p in made] == ['table_ii.png']
    for path in tmp_path.glob('*.png'):
        assert path.read_bytes().startswith(b'\x89PNG')
