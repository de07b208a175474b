"""The reader tools on tests/data/paper_1period.mcap, a recording by an earlier version of the
recorder (tests/data/make_recording.py), and on unfinished copies of it; no ROS started.

The committed file and what reading it gave when it was written (paper_1period.json) stay as
they are: a change that makes these tests fail breaks reading the files users already have.
"""

import importlib.util
import json
from pathlib import Path

from mcap.reader import make_reader
import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from conftest import ROOT
from fuzzy_fl_controller.closed_loop import simulate
from fuzzy_fl_controller.log_reader import read_run
from fuzzy_fl_controller.mcap_format import truss_typestore
from fuzzy_fl_controller.mcap_reader import McapFile, McapReadError
from fuzzy_fl_controller.metrics import METRIC_KEYS, compute_metrics
from fuzzy_fl_controller.scenario import configs_from_tree, parse_parameter_tree, read_yaml
from fuzzy_fl_controller.tools import analyze, recheck, replay

DATA = Path(ROOT, 'tests', 'data')
RECORDING = DATA / 'paper_1period.mcap'
EXPECTED = json.loads((DATA / 'paper_1period.json').read_text())


def _fingerprint(log):
    spec = importlib.util.spec_from_file_location('make_recording', DATA / 'make_recording.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return json.loads(json.dumps(module.fingerprint(log), sort_keys=True))


@pytest.fixture
def cut_copy(tmp_path):
    """A copy of the recording cut inside a chunk, as a recorder killed mid-write leaves it."""
    data = RECORDING.read_bytes()
    path = tmp_path / 'cut.mcap'
    path.write_bytes(data[:int(len(data) * 0.6)])
    return path


def test_the_recording_reads_as_when_it_was_written():
    log = read_run(str(RECORDING))
    assert not log.truncated and log.warning is None
    assert _fingerprint(log) == EXPECTED


def test_the_indexed_mcap_reader_and_rosbags_read_it():
    with open(RECORDING, 'rb') as f:
        reader = make_reader(f)
        counts = {reader.get_summary().channels[c].topic: n for c, n in
                  reader.get_summary().statistics.channel_message_counts.items()}
    for topic, n in EXPECTED['counts'].items():
        assert counts[topic] == n
    with AnyReader([RECORDING], default_typestore=truss_typestore()) as bag:
        conns = [c for c in bag.connections if c.topic == '/truss/state']
        steps = [bag.deserialize(raw, c.msgtype).step for c, _, raw in bag.messages(conns)]
    assert steps == list(range(EXPECTED['counts']['/truss/state']))


def test_recheck_reproduces_every_recorded_command():
    report = recheck.recheck(str(RECORDING))
    assert report['warning'] is None
    assert report['compared'] == EXPECTED['counts']['/truss/force_command']
    assert report['max_abs_delta'] == 0.0 and report['first_divergence'] is None


def test_analyze_gives_the_metrics_of_simulate(tmp_path):
    assert analyze.main([str(RECORDING), '--out', str(tmp_path)]) == 0
    tree = parse_parameter_tree(read_yaml(EXPECTED['metadata']['run_parameters']['yaml']))
    plant, controller = configs_from_tree(tree)
    traj = simulate(plant, controller, 1.0)
    expected = compute_metrics(traj.x, traj.force, controller.config.x_desired[0])
    got = json.loads((tmp_path / 'fuzzy' / 'metrics.json').read_text())
    for key in METRIC_KEYS:
        assert abs(got[key] - expected[key]) <= 1e-12, key


def test_a_cut_file_reads_up_to_its_last_complete_chunk(cut_copy):
    full = read_run(str(RECORDING))
    log = read_run(str(cut_copy))
    n = len(log.states['step'])
    assert log.truncated and 0 < n < len(full.states['step'])
    assert np.array_equal(log.states['step'], full.states['step'][:n])    # a prefix, no gap
    assert np.array_equal(log.states['x'], full.states['x'][:n])
    assert 'is unfinished' in log.warning and 'scripts/recover' in log.warning
    assert log.metadata['run_parameters'] == full.metadata['run_parameters']


def test_the_reader_tools_accept_a_cut_file_and_warn(cut_copy, tmp_path, capsys):
    assert analyze.main([str(cut_copy), '--out', str(tmp_path / 'analysis')]) == 0
    assert 'analyze: warning: ' in capsys.readouterr().err
    assert recheck.main([str(cut_copy)]) == 0
    assert 'recheck: warning: ' in capsys.readouterr().err
    recording = replay.Recording(str(cut_copy))
    assert 'is unfinished' in recording.warning
    n = read_run(str(cut_copy)).counts['/truss/state']
    assert recording.channels['/truss/state'].count == n
    assert sum(1 for t, _, _ in recording.messages(['/truss/state'], 0)) == n


def test_not_an_mcap_file_is_named(tmp_path):
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(b'hello')
    with pytest.raises(McapReadError, match='is not an MCAP file'):
        McapFile(str(bad))
    with pytest.raises(McapReadError, match='no such file'):
        McapFile(str(tmp_path / 'missing.mcap'))
