"""The reader tools on a committed recording and on unfinished copies of it; no ROS started.

tests/data/paper_1period.mcap is a recording by an earlier version of the recorder
(tests/data/make_recording.py). The committed file and what reading it gave when it was
written (paper_1period.json) stay as they are: a change that makes these tests fail breaks
reading the files users already have.
"""

import importlib.util
import json
from pathlib import Path
import subprocess

from mcap.reader import make_reader
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
import yaml

from conftest import ROOT
from fuzzy_fl_controller.core.closed_loop import simulate
from fuzzy_fl_controller.core.metrics import METRIC_KEYS, compute_metrics
from truss_recording.mcap_format import truss_typestore
from truss_recording.reader import McapFile, McapReadError
from truss_recording.replay import Recording
from truss_recording.tools import info, recover
from truss_runtime.param_files import parse_parameter_tree, read_yaml
from truss_studies.run_log import read_run
from truss_studies.scenario import configs_from_tree
from truss_studies.tools import analyze, recheck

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
    """Return a copy of the recording cut inside a chunk, as a killed recorder leaves it."""
    data = RECORDING.read_bytes()
    path = tmp_path / 'cut.mcap'
    path.write_bytes(data[:int(len(data) * 0.6)])
    return path


def test_the_recording_reads_as_when_it_was_written():
    log = read_run(str(RECORDING))
    assert not log.truncated and log.warning is None
    assert _fingerprint(log) == EXPECTED


def test_steps_recorded_counts_each_plant_and_control_step_once():
    """Check that steps_recorded counts each plant and control step once.

    One state per plant step and one command per control step: the copies of a re-sent
    lockstep request (and of its repeated answer) count once.
    """
    from truss_studies.run_log import RunLog
    log = read_run(str(RECORDING))
    assert log.steps_recorded() == (2000, 400)
    resent = {k: np.concatenate([v[:1], v]) for k, v in log.states.items()}
    repeated = {k: np.concatenate([v[:1], v]) for k, v in log.commands.items()}
    copy = RunLog(log.path, resent, repeated, log.status, log.metadata)
    assert len(copy.states['step']) == 2001 and len(copy.commands['step']) == 401
    assert copy.steps_recorded() == (2000, 400)
    assert copy.steps_recorded().commands == 400


def test_a_namespace_not_recorded_is_an_error_listing_those_recorded(capsys):
    from truss_studies.run_log import NamespaceNotFound
    assert read_run(str(RECORDING), '/').steps_recorded() == (2000, 400)
    with pytest.raises(NamespaceNotFound, match="no truss topics in namespace '/rig_a' "
                       r"\(no /rig_a/truss/state\); namespaces recorded: '/'$"):
        read_run(str(RECORDING), 'rig_a')
    assert recheck.main([str(RECORDING), '--namespace', '/rig_a']) == 2
    assert "namespaces recorded: '/'" in capsys.readouterr().err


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
    recording = Recording(str(cut_copy))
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


def test_info_prints_what_ros2_bag_info_prints_and_the_run(capsys):
    assert info.main([str(RECORDING)]) == 0
    out = capsys.readouterr().out
    for label in ('Files:             paper_1period.mcap', 'Storage id:        mcap',
                  'ROS Distro:        jazzy', 'Duration:', 'Start:', 'End:',
                  f"Messages:          {sum(EXPECTED['counts'].values()) + 383}",
                  'File state:        finished', 'Time mode:         lockstep',
                  'Git revision:      ' + EXPECTED['metadata']['run']['git_revision'],
                  '      mode: fuzzy'):
        assert label in out, label
    for topic, n in EXPECTED['counts'].items():
        row = next(line for line in out.splitlines() if f'Topic: {topic} |' in line)
        assert f'| Count: {n} | Serialization Format: cdr | Rate: ' in row, row
    log = read_run(str(RECORDING))
    rate = (n - 1) / ((log.states['log_time'][-1] - log.states['log_time'][0]) / 1e9)
    assert f'Rate: {rate:.1f} Hz' in next(line for line in out.splitlines()
                                          if 'Topic: /truss/state |' in line)


def test_info_says_a_file_is_unfinished(cut_copy, capsys):
    assert info.main([str(cut_copy)]) == 0
    out = capsys.readouterr().out
    n = read_run(str(cut_copy)).counts['/truss/state']
    assert 'File state:        UNFINISHED: ' in out and 'scripts/recover' in out
    assert f'Topic: /truss/state | Type: truss_msgs/msg/TrussState | Count: {n} |' in out
    assert info.main([str(cut_copy.parent / 'missing.mcap')]) == 2


def test_recover_of_a_cut_file_keeps_every_complete_message(cut_copy, tmp_path, capsys):
    out = tmp_path / 'recovered.mcap'
    assert recover.main([str(cut_copy), str(out)]) == 0
    report = capsys.readouterr().out
    cut = read_run(str(cut_copy))
    kept = sum(McapFile(str(cut_copy)).topic_counts().values())
    assert f'kept {kept} messages' in report and 'unfinished: readable up to byte' in report
    fixed = read_run(str(out))
    assert not fixed.truncated and fixed.metadata['run'] == cut.metadata['run']
    for name in ('step', 'x', 'x_dot', 'force', 'log_time', 'publish_time'):
        assert np.array_equal(fixed.states[name], cut.states[name]), name
    assert np.array_equal(fixed.commands['force'], cut.commands['force'])
    bag = yaml.safe_load(fixed.metadata['rosbag2']['serialized_metadata'])
    original = yaml.safe_load(EXPECTED['metadata']['rosbag2']['serialized_metadata'])
    assert bag['message_count'] == kept
    by_topic = {t['topic_metadata']['name']: t for t in bag['topics_with_message_count']}
    for t in original['topics_with_message_count']:    # same types, QoS and type hashes
        mine = by_topic[t['topic_metadata']['name']]['topic_metadata']
        assert mine == t['topic_metadata']
    assert recover.main([str(cut_copy), str(out)]) == 2          # never overwrites
    assert 'exists' in capsys.readouterr().err


def test_recover_of_a_finished_file_keeps_it_whole(tmp_path, capsys):
    out = tmp_path / 'copy.mcap'
    assert recover.main([str(RECORDING), str(out)]) == 0
    assert 'finished (footer present)' in capsys.readouterr().out
    assert _fingerprint(read_run(str(out)))['states'] == EXPECTED['states']


def test_installed_tools_work_outside_the_checkout(tmp_path):
    """Check that the installed tools work from a directory outside the checkout.

    The installed executables (as ros2 run finds them) from another directory: info on the
    recording; the default parameter file comes from the package's share directory.
    """
    from truss_runtime.param_files import packaged_parameter_file
    from truss_runtime.processes import find_executable
    shipped = Path(packaged_parameter_file('truss_bringup'))
    assert shipped.read_text() == Path(ROOT, 'config', 'paper.yaml').read_text()
    assert shipped.parts[-4:-1] == ('share', 'truss_bringup', 'config')
    result = subprocess.run([find_executable('truss_recording', 'info'), str(RECORDING)],
                            cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'Messages:          3183' in result.stdout
    result = subprocess.run([find_executable('truss_studies', 'simulate'), '--params',
                             str(shipped), '--periods', '0.1', '--out', str(tmp_path / 'sim')],
                            cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
