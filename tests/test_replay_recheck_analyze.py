"""scripts/replay, scripts/recheck and scripts/analyze on short recorded lockstep runs."""

import json
import signal
import struct
import subprocess
import sys

from mcap.reader import make_reader
import numpy as np
import pytest

from conftest import PAPER_YAML, run_experiment, spin_until
from fuzzy_fl_controller.core.closed_loop import simulate, theorem_numbers
from fuzzy_fl_controller.core.metrics import (
    DIVERGENCE_KEYS,
    METRIC_KEYS,
    THEOREM_KEYS,
    compute_metrics,
)
from truss_plant.core.chaos import poincare_section
from truss_recording import mcap_format
from truss_recording import replay as player
from truss_recording.tools import replay
from truss_runtime import contract
from truss_studies.analyze import load_run, poincare_points
from truss_studies.scenario import load_scenario
from truss_studies.tools import analyze, recheck

PERIODS = 2
MODES = ('fl', 'fuzzy', 'off')
TOPICS = tuple(t.resolve() for t in contract.RECORDED_TOPICS)   # as the runner records them
STATE, COMMAND, STATUS = (t.resolve() for t in contract.LOOP_TOPICS)


def _mode_override(mode):
    return f"fuzzy_fl_controller.mode='{mode}'"


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """One recorded lockstep run of PERIODS forcing periods per mode: {mode: run.mcap}."""
    paths = {}
    for mode in MODES:
        out = tmp_path_factory.mktemp(f'run_{mode}')
        result = run_experiment(out, periods=PERIODS, timeout=60,
                                overrides=[_mode_override(mode)], wait=120)
        assert result.returncode == 0, result.stderr
        paths[mode] = str(out / 'run.mcap')
    return paths


def recorded_messages(path):
    """{topic: [serialized message, ...]} in log-time order, straight from the file."""
    out = {}
    with open(path, 'rb') as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append(message.data)
    return out


def replay_into(node, path, *args, expect=None):
    """Run scripts/replay at rate 50 into raw reliable KEEP_ALL subscriptions of TOPICS.

    After it exits, spin until ``expect`` ({topic: count}) messages arrived (30 s at most).
    Returns ({topic: raw messages received}, exit code, stderr).
    """
    got = {t: [] for t in TOPICS}
    for topic in TOPICS:
        cls = contract.find_topic(topic)[0].msg_class()
        node.create_subscription(cls, topic, lambda data, t=topic: got[t].append(data),
                                 contract.LOOP_QOS, raw=True)
    proc = subprocess.Popen(
        [sys.executable, '-m', 'truss_recording.tools.replay', path, '--rate', '50',
         '--wait-for-subscribers', '1', '--wait-for-all-acked', '20000', *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        spin_until(node, lambda: proc.poll() is not None, timeout=60)
        spin_until(node, lambda: all(len(got[t]) >= n for t, n in (expect or {}).items()),
                   timeout=30)                             # what is still on its way
    finally:
        if proc.poll() is None:
            proc.kill()
        _, err = proc.communicate(timeout=10)
    return got, proc.returncode, err


# ----------------------------------------------------------------- replay


def test_replay_delivers_every_message_in_order(runs, ros_node):
    path = runs['fuzzy']
    ref = recorded_messages(path)
    got, code, err = replay_into(ros_node, path,
                                 expect={t: len(m) for t, m in ref.items()})
    assert code == 0, err
    assert len(ref[STATE]) == PERIODS * 2000
    for topic in TOPICS:         # the recorded /clock is replayed like any topic
        assert len(got[topic]) == len(ref[topic]), topic
        assert got[topic] == ref[topic], topic


def test_replay_topics_filter_and_playback_clock(runs, ros_node):
    path = runs['fl']
    ref = recorded_messages(path)
    got, code, err = replay_into(ros_node, path, '--topics', COMMAND, '--clock', '100',
                                 expect={COMMAND: len(ref[COMMAND])})
    assert code == 0, err
    assert got[COMMAND] == ref[COMMAND]
    assert got[STATE] == [] and got[STATUS] == []
    with open(path, 'rb') as f:
        stats = make_reader(f).get_summary().statistics
    clock = [sec * 10**9 + nsec for sec, nsec in
             (struct.unpack_from('<iI', data, 4) for data in got[contract.CLOCK.name])]
    assert len(clock) >= 2
    # the playback time (recorded log time), not the recorded simulation-time /clock: a tick
    # every 0.01 s wall = 0.5 s of log time at rate 50, from the start, and the end last.
    # /clock is KEEP_LAST 1, so a tick may be superseded before this reader has matched the
    # writer: the first one received is on the grid, not necessarily the start itself.
    start, end = stats.message_start_time, stats.message_end_time
    tick = 50 * 10**9 // 100
    assert clock[-1] == end
    for ns in clock[:-1]:
        k = round((ns - start) / tick)
        assert 0 <= k and abs(ns - start - k * tick) < 1000 and ns <= end, ns
    assert clock[0] - start <= 4 * tick
    assert all(a <= b for a, b in zip(clock, clock[1:]))


def test_replay_rejects_missing_file_unknown_topic_and_garbage(runs, tmp_path, capsys):
    assert replay.main([str(tmp_path / 'nope.mcap')]) == 2
    assert 'nope.mcap: no such file' in capsys.readouterr().err
    assert replay.main([runs['fl'], '--topics', STATE, '/nope']) == 2
    assert "topic '/nope' is not in" in capsys.readouterr().err
    garbage = tmp_path / 'garbage.mcap'
    garbage.write_bytes(b'not an mcap file at all')
    assert replay.main([str(garbage)]) == 2
    assert 'is not an MCAP file' in capsys.readouterr().err


def test_replay_loop_stops_cleanly_on_sigint(runs, ros_node):
    from truss_msgs.msg import TrussState
    received = []                               # serialized states: counted, not decoded
    ros_node.create_subscription(TrussState, contract.STATE.name, received.append,
                                 contract.LOOP_QOS, raw=True)
    proc = subprocess.Popen(                    # a pass (PERIODS periods) in about 0.25 s
        [sys.executable, '-m', 'truss_recording.tools.replay', runs['off'], '--loop',
         '--rate', '100'], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        stdin=subprocess.DEVNULL)
    try:
        assert any('[mcap_player]: playing' in line for line in iter(proc.stderr.readline, ''))
        one_pass = PERIODS * 2000                 # states per pass: more than two = it loops
        assert spin_until(ros_node, lambda: len(received) > 2 * one_pass, 60.0), \
            f'{len(received)} states received within 60 s: fewer than two passes'
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    interrupted = [line for line in err.splitlines() if 'interrupted after' in line]
    assert interrupted and int(interrupted[0].split()[-2]) > 2 * PERIODS * 2000


def test_replay_qos_follows_the_recorded_offers(runs):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
    recording = player.Recording(runs['fl'])
    state = recording.channels[STATE].qos   # offers recorded without a history
    assert (state.reliability, state.durability, state.history) == (
        ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, HistoryPolicy.KEEP_ALL)
    offered = mcap_format.offered_qos_yaml([mcap_format.qos('keep_last', 7, 'best_effort',
                                                            'transient_local')])
    q = player.publisher_qos(offered)
    assert (q.reliability, q.durability, q.history, q.depth) == (
        ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.TRANSIENT_LOCAL,
        HistoryPolicy.KEEP_LAST, 7)
    assert player.publisher_qos('[not: yaml') is player.LOOP_QOS


# ----------------------------------------------------------------- recheck


@pytest.mark.parametrize('mode', MODES)
def test_recheck_of_an_unmodified_run_reproduces_every_command(runs, mode, capsys):
    assert recheck.main([runs[mode]]) == 0
    assert 'max |du|: 0 ' in capsys.readouterr().out
    report = recheck.recheck(runs[mode])
    assert report['max_abs_delta'] == 0.0 and report['first_divergence'] is None
    assert report['compared'] == PERIODS * 400 and report['mode'] == mode


def test_recheck_with_another_lambda_diverges(runs, tmp_path, capsys):
    out = tmp_path / 'recheck.json'
    code = recheck.main([runs['fuzzy'], '--set', 'fuzzy_fl_controller.lambda=0.8',
                         '--json', str(out)])
    assert code == 1
    assert 'first divergence: step 0, tau 0' in capsys.readouterr().out
    report = json.loads(out.read_text())
    assert not report['within_tolerance'] and report['max_abs_delta'] > 1e-3
    assert report['first_divergence']['step'] == 0


# ----------------------------------------------------------------- analyze


@pytest.fixture(scope='module')
def analysis(runs, tmp_path_factory):
    out = tmp_path_factory.mktemp('analysis')
    assert analyze.main([runs[m] for m in MODES] + ['--out', str(out)]) == 0
    return out


@pytest.mark.parametrize('mode', MODES)
def test_analysis_metrics_equal_simulate(analysis, mode):
    plant, controller, _ = load_scenario(PAPER_YAML, [_mode_override(mode)])
    traj = simulate(plant, controller, PERIODS)
    expected = compute_metrics(traj.x, traj.force, controller.config.x_desired[0])
    got = json.loads((analysis / mode / 'metrics.json').read_text())
    assert set(got) == set(METRIC_KEYS + DIVERGENCE_KEYS + THEOREM_KEYS)  # a lockstep log
    assert got['diverged'] is False and got['diverged_tau'] is None
    expected.update(theorem_numbers(traj, plant, controller.config))
    for key in METRIC_KEYS + THEOREM_KEYS:
        assert abs(got[key] - expected[key]) <= 1e-9, key


def test_analysis_writes_the_figures_and_the_index(analysis):
    pngs = ['figure3_fl.png', 'figure4_fuzzy.png', 'tracking_error.png', 'fl/x_u.png',
            'fuzzy/x_u.png', 'off/x_u.png', 'off/phase_portrait.png', 'off/poincare.png',
            'off/potential.png']
    for rel in pngs:
        data = (analysis / rel).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10_000, rel
    index = (analysis / 'index.md').read_text()
    for rel in pngs:
        assert f']({rel})' in index, rel
    for mode in MODES:
        assert f'| {mode} | {mode} | lockstep | {PERIODS * 2000} |' in index


def test_poincare_section_of_the_off_run_is_the_stroboscopic_map(runs):
    run = load_run(runs['off'])
    points = poincare_points(run)
    reference = np.array([run.plant.initial_state]
                         + poincare_section(run.plant, PERIODS - 1))
    assert points.shape == (PERIODS, 2)
    assert np.max(np.abs(points - reference)) <= 1e-9
