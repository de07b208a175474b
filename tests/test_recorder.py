"""MCAP recording: rosbag2-compatible format, nothing lost, readable after a SIGKILL."""

from pathlib import Path
import re
import signal
import subprocess
import time

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
import yaml

from conftest import PAPER_YAML, run_experiment, spin_until, wait_for
from fuzzy_fl_controller.core.closed_loop import simulate
from truss_recording.info import describe
from truss_recording.mcap_format import truss_typestore
from truss_runtime import param_files
from truss_runtime.contract import COMMAND, STATE
from truss_runtime.processes import find_executable
from truss_runtime.status import read_status
from truss_studies.run_log import read_run
from truss_studies.scenario import configs_from_tree, load_scenario
from truss_studies.tools import recheck

PERIODS = 40


@pytest.fixture(scope='module')
def paper_run(tmp_path_factory):
    """One 40-period lockstep run of the paper case (fuzzy), recorded by run_experiment."""
    out = tmp_path_factory.mktemp('paper_run')
    result = run_experiment(out, periods=PERIODS)
    assert result.returncode == 0, result.stderr
    return out


def test_a_40_period_run_holds_every_state_and_command_once(paper_run):
    log = read_run(str(paper_run / 'run.mcap'))
    assert not log.truncated
    assert list(log.states['step']) == list(range(80000))       # one per plant step
    assert list(log.commands['step']) == list(range(0, 80000, 5))  # one per control step
    assert len(log.status['step']) == 16000


def test_recorded_states_decode_to_exactly_what_the_plant_computed(paper_run):
    plant, controller, _ = load_scenario(PAPER_YAML, [])
    ref = simulate(plant, controller, PERIODS)
    traj = read_run(str(paper_run / 'run.mcap')).trajectory()
    assert np.array_equal(traj.x, ref.x) and np.array_equal(traj.x_dot, ref.x_dot)
    assert np.array_equal(traj.force, ref.force) and np.array_equal(traj.tau, ref.tau)


def test_rosbags_and_mcap_ros2_read_the_same_messages(paper_run):
    path = paper_run / 'run.mcap'
    with open(path, 'rb') as f:
        by_mcap = [(ch.topic, m.log_time, msg) for _, ch, m, msg in
                   make_reader(f, decoder_factories=[DecoderFactory()])
                   .iter_decoded_messages(topics=[COMMAND.resolve()])]
    with AnyReader([Path(path)], default_typestore=truss_typestore()) as reader:
        conns = [c for c in reader.connections if c.topic == COMMAND.resolve()]
        by_rosbags = [(c.topic, t, reader.deserialize(raw, c.msgtype))
                      for c, t, raw in reader.messages(connections=conns)]
    assert len(by_mcap) == len(by_rosbags) == 16000
    for (_, t1, a), (_, t2, b) in zip(by_mcap, by_rosbags):
        assert t1 == t2 and a.step == b.step and a.force == b.force
        assert (a.header.stamp.sec, a.header.stamp.nanosec) == (b.header.stamp.sec,
                                                                b.header.stamp.nanosec)


def test_file_has_the_rosbag2_layout(paper_run):
    with open(paper_run / 'run.mcap', 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == 'ros2'
    schemas = {s.name: s for s in summary.schemas.values()}
    state = schemas['truss_msgs/msg/TrussState']
    assert state.encoding == 'ros2msg'
    text = state.data.decode()
    assert 'bool command_requested' in text
    assert '=' * 80 + '\nMSG: std_msgs/Header\n' in text
    assert '=' * 80 + '\nMSG: builtin_interfaces/Time\n' in text
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        qos = yaml.safe_load(channel.metadata['offered_qos_profiles'])
        assert qos and qos[0]['reliability'] == 'reliable'
    stats = summary.statistics
    assert stats.message_count == sum(stats.channel_message_counts.values()) > 112000
    bag = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
    assert bag['storage_identifier'] == 'mcap' and bag['version'] == 9
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in bag['topics_with_message_count']}
    assert counts[STATE.resolve()] == 80000 and counts[COMMAND.resolve()] == 16000
    assert all(t['topic_metadata']['type_description_hash'].startswith('RIHS01_')
               for t in bag['topics_with_message_count'])


def test_run_provenance_is_stored(paper_run):
    log = read_run(str(paper_run / 'run.mcap'))
    assert log.metadata['run_parameters']['yaml'] == (paper_run / 'parameters.yaml').read_text()
    assert log.metadata['run']['time_mode'] == 'lockstep'
    assert log.metadata['run']['git_revision'] not in ('', 'unknown')


def record_by_hand(node_processes, tmp_path, namespace=None):
    """Record a lockstep run of 2 periods of the paper case as a user does by hand.

    ``recorder_node`` with nothing but ``output`` (and a status file), in ``namespace`` with
    the pair; returns the path of the recording once the recorder has finished it.
    """
    out = tmp_path / 'by_hand.mcap'
    ns = ['-r', f'__ns:={namespace}'] if namespace else []
    recorder = node_processes('truss_recording', 'recorder_node', '-p', f'output:={out}', *ns)
    controller = node_processes('fuzzy_fl_controller', 'controller_node', '--params-file',
                                PAPER_YAML, '-p', 'expected_subscribers:=2', *ns)
    plant = node_processes('truss_plant', 'plant_node', '--params-file', PAPER_YAML,
                           '-p', 'periods:=2.0', '-p', 'shutdown_when_done:=true',
                           '-p', 'expected_subscribers:=2', *ns)
    wait_for(lambda: plant.poll() is not None, 120, 'the plant ending its 2 periods')
    assert plant.poll() == 0, plant.log_tail()
    assert controller.stop() == 0, controller.log_tail()
    assert recorder.stop() == 0, recorder.log_tail()
    fully_qualified = (namespace or '') + '/'
    assert recorder.status()['run_parameters'] == [
        fully_qualified + 'truss_plant', fully_qualified + 'fuzzy_fl_controller']
    return out


def test_a_recording_made_by_hand_carries_the_run_metadata(node_processes, tmp_path, capsys):
    """Record by hand (no run_parameters_file), in a namespace: the run metadata is there.

    ``recorder_node -r __ns:=/rig_a`` with its default topics records /rig_a/truss/* (and
    /clock) and reads the parameters of the running plant and controller of /rig_a; info
    shows them and recheck needs no --params.
    """
    from truss_recording.reader import McapFile
    from truss_runtime.contract import RECORDED_TOPICS
    out = record_by_hand(node_processes, tmp_path, '/rig_a')
    channels = McapFile(str(out)).contents.channels.values()
    assert {c.topic for c in channels} == {t.resolve('/rig_a') for t in RECORDED_TOPICS}
    log = read_run(str(out), '/rig_a')
    assert log.steps_recorded() == (4000, 800)
    assert log.metadata['run']['time_mode'] == 'lockstep'
    assert log.metadata['run']['git_revision'] not in ('', 'unknown')
    tree = param_files.parse_parameter_tree(param_files.read_yaml(
        log.metadata['run_parameters']['yaml']))
    assert list(tree) == ['truss_plant', 'fuzzy_fl_controller'], list(tree)
    assert not any('use_sim_time' in params for params in tree.values())
    plant, controller = configs_from_tree(tree)          # what the offline tools validate
    paper_plant, paper_controller, _ = load_scenario(PAPER_YAML, [])
    assert plant.as_dict() == paper_plant.as_dict()
    assert controller.config.as_dict() == paper_controller.config.as_dict()
    assert tree['truss_plant']['periods'] == 2.0 and tree['truss_plant']['time_mode'] == 'lockstep'
    text = describe(str(out))
    assert re.search(r'^Time mode: +lockstep$', text, re.M), text
    assert re.search(r'^Run parameters:$', text, re.M) and '    lambda: 0.6' in text, text
    capsys.readouterr()
    assert recheck.main([str(out), '--namespace', '/rig_a']) == 0
    printed = capsys.readouterr().out
    assert "(metadata 'run_parameters')" in printed and 'max |du|: 0 ' in printed, printed


def test_times_are_receive_time_and_header_stamp(paper_run):
    log = read_run(str(paper_run / 'run.mcap'))
    stamps = np.round(log.states['tau'] * 1e9).astype(np.int64)   # seconds_per_tau = 1
    assert np.max(np.abs(log.states['publish_time'] - stamps)) <= 1
    assert np.all(np.diff(log.states['log_time']) >= 0)
    assert abs(log.states['log_time'][0] / 1e9 - time.time()) < 3600


FLUSH_PERIOD = 0.5
TIMER_LATENESS = 0.25      # the flush timer may run this late on a loaded machine


def _kill_recorder_mid_run(ros_node, out):
    """Record a realtime run to ``out`` and SIGKILL the recorder about 3 s in.

    Returns the wall time of the kill (ns), the plant's state rate (per wall second) and the
    steps a probe received (a realtime plant drops what a full history refuses: gaps for
    everyone).
    """
    from truss_msgs.msg import TrussState
    from truss_runtime.contract import LOOP_QOS
    seen = []
    ros_node.create_subscription(TrussState, STATE.name, lambda m: seen.append(m.step),
                                 LOOP_QOS)
    recorder = subprocess.Popen([find_executable('truss_recording', 'recorder_node'),
                                 '--ros-args', '-p', f'output:={out}',
                                 '-p', f'flush_period:={FLUSH_PERIOD}'])
    plant = subprocess.Popen([find_executable('truss_plant', 'plant_node'), '--ros-args',
                              '--params-file', PAPER_YAML, '-p', 'time_mode:=realtime',
                              '-p', 'expected_subscribers:=0', '-p', 'seconds_per_tau:=0.05'])
    rate = 1.0 / (np.pi / 500 * 0.05)            # states per wall second: 1/(h seconds_per_tau)
    try:
        assert spin_until(ros_node, lambda: len(seen) > 3 * rate, 30.0), \
            f'the plant published {len(seen)} states in 30 s, expected {3 * rate:.0f}'
        killed_at = time.time_ns()
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(10)
    finally:
        if recorder.poll() is None:
            recorder.kill()
        plant.send_signal(signal.SIGINT)
        assert plant.wait(10) == 0
    # the killed recorder's subscriptions stay in this test's domain until their lease ends;
    # the next test has a domain of its own (conftest.py)
    return killed_at, rate, seen


def test_a_killed_recording_loses_at_most_the_last_flush_period_and_recovers(
        ros_node, tmp_path, capsys):
    """Kill the recorder mid-run (SIGKILL): at most the last flush period is lost.

    What the recorder received up to its last flush (every flush_period) reads back, in
    order and without gaps; only what came after it is lost. scripts/recover keeps at least
    what mcap's streaming reader sees in the killed file; then rosbags and the indexed mcap
    reader, which refuse the killed file, read it.
    """
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    from truss_recording.tools import recover
    killed = tmp_path / 'killed.mcap'
    killed_at, rate, seen = _kill_recorder_mid_run(ros_node, killed)
    log = read_run(str(killed))
    steps = list(log.states['step'])
    assert log.truncated and len(steps) > rate   # states of at least one second kept
    # the probe's Python callbacks may lag the recorder by seconds of states: take the rest
    # of what its reader already holds, then compare where both received (on a loaded machine
    # the probe's reader may not get the last states before the plant's writer is gone)
    spin_until(ros_node, lambda: seen[-1] >= steps[-1], 10.0)
    first = max(steps[0], seen[0])               # both subscribed (the plant did not wait)
    last = min(steps[-1], seen[-1])
    published = [s for s in seen if first <= s <= last]
    assert len(published) > rate, f'the probe and the recording share {len(published)} states'
    assert [s for s in steps if first <= s <= last] == published, \
        'the recording misses states the plant published'
    lost_window = (killed_at - int(log.states['log_time'][-1])) / 1e9
    assert lost_window <= FLUSH_PERIOD + TIMER_LATENESS, \
        f'the last {lost_window:.3f} s before the kill were lost (flush_period {FLUSH_PERIOD})'

    streamed = 0
    with open(killed, 'rb') as f:
        try:
            for record in StreamReader(f).records:
                streamed += isinstance(record, Message)
        except Exception:                        # the torn end
            pass
    with pytest.raises(Exception, match='magic'):        # rosbags refuses the killed file
        with AnyReader([killed], default_typestore=truss_typestore()) as bag:
            bag.message_count
    out = tmp_path / 'recovered.mcap'
    assert recover.main([str(killed), str(out)]) == 0
    printed = capsys.readouterr().out
    kept = int(re.search(r'kept (\d+) messages', printed).group(1))
    assert kept >= streamed > 0
    assert re.search(r'unfinished: readable up to byte \d+', printed), printed
    with open(out, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary.statistics.message_count == kept
        bag_info = yaml.safe_load({m.name: m.metadata for m in reader.iter_metadata()}
                                  ['rosbag2']['serialized_metadata'])
        recovered = [m.step for _, _, _, m in reader.iter_decoded_messages(
            topics=[STATE.resolve()])]
    assert bag_info['message_count'] == kept
    assert recovered == steps                    # every state, in order
    with AnyReader([out], default_typestore=truss_typestore()) as bag:
        assert bag.message_count == kept
        conns = [c for c in bag.connections if c.topic == STATE.resolve()]
        assert [bag.deserialize(raw, c.msgtype).step
                for c, _, raw in bag.messages(conns)] == steps


def test_recorder_refuses_to_overwrite(tmp_path):
    out = tmp_path / 'exists.mcap'
    out.write_bytes(b'keep me')
    result = subprocess.run([find_executable('truss_recording', 'recorder_node'),
                             '--ros-args', '-p', f'output:={out}'], capture_output=True,
                            text=True, timeout=30)
    assert result.returncode == 2 and 'the file exists' in result.stderr
    assert out.read_bytes() == b'keep me'


BURST = 5000


def _burst_into_recorder(ros_node, out, *recorder_params, before_stop=lambda pub: None):
    """Publish BURST states as fast as the recorder takes them, then SIGINT the recorder.

    The SIGINT comes right after the last publish (and after ``before_stop(pub)``). Returns
    (exit code, recorder log, recorded steps, recorder status).
    """
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    from conftest import spin_until
    from truss_msgs.msg import TrussState
    from truss_runtime.contract import LOOP_QOS
    status_file = f'{out}.status.json'
    args = ['-p', f'output:={out}', '-p', f'status_file:={status_file}']
    for param in recorder_params:
        args += ['-p', param]
    recorder = subprocess.Popen([find_executable('truss_recording', 'recorder_node'),
                                 '--ros-args', *args], stderr=subprocess.PIPE, text=True)
    pub = ros_node.create_publisher(TrussState, STATE.name, LOOP_QOS)
    try:
        # matched on the writer's side is enough: a reliable KEEP_ALL writer keeps every
        # sample until this reader acknowledged it, and repairs what a reader that matched
        # it later did not take, on its next heartbeat (50 ms, config/fastdds_profiles.xml)
        assert spin_until(ros_node, lambda: pub.get_subscription_count() > 0, 20.0), \
            'the recorder did not subscribe the state topic within 20 s'
        for step in range(BURST):
            msg = TrussState(step=step, tau=step * 0.001, x=0.1)
            while True:
                try:
                    pub.publish(msg)
                    break
                except _rclpy.RCLError:           # history full: the recorder is behind
                    time.sleep(0.001)
        before_stop(pub)
        recorder.send_signal(signal.SIGINT)
        _, log = recorder.communicate(timeout=60)
    finally:
        if recorder.poll() is None:
            recorder.kill()
            recorder.communicate()
    return (recorder.returncode, log, read_run(str(out)).states['step'],
            read_status(status_file))


def test_stopped_right_after_a_burst_the_recorder_keeps_every_message(ros_node, tmp_path):
    """Check that a recorder stopped right after a burst keeps every message.

    SIGINT right after a publisher's last message, the publisher still up: the recorder
    knows the run's last step and takes messages until it has it, so nothing is lost
    (without that drain, or with a short quiet window instead, a recorder on a loaded
    machine loses part of such a burst).
    """
    code, log, steps, status = _burst_into_recorder(
        ros_node, tmp_path / 'burst.mcap', f'last_step:={BURST - 1}', 'drain_limit:=60.0')
    assert code == 0, log
    assert status['drain']['complete'] and status['final'], status
    assert np.array_equal(steps, np.arange(BURST)), (len(steps), BURST)


def test_the_drain_ends_when_every_publisher_is_gone(ros_node, tmp_path):
    """Check that, without last_step, the drain ends when every publisher is gone.

    The publisher leaves once the recorder's reader acknowledged every sample; the recorder,
    stopped right then, writes what it had not taken yet.
    """
    from rclpy.duration import Duration

    def leave(pub):
        assert pub.wait_for_all_acked(Duration(seconds=30)), 'samples not acknowledged in 30 s'
        ros_node.destroy_publisher(pub)

    code, log, steps, status = _burst_into_recorder(ros_node, tmp_path / 'gone.mcap',
                                                    'drain_limit:=60.0', before_stop=leave)
    assert code == 0, log
    assert status['drain']['complete'] and status['final'], status
    assert np.array_equal(steps, np.arange(BURST)), (len(steps), BURST)


def test_a_drain_that_gives_up_says_what_it_still_expected(ros_node, tmp_path):
    """last_step never comes: after drain_limit the recorder warns with what it expected."""
    code, log, steps, status = _burst_into_recorder(
        ros_node, tmp_path / 'gives_up.mcap', f'last_step:={BURST}', 'drain_limit:=1.0')
    assert code == 0, log
    assert not status['drain']['complete'] and status['drain']['still_expected'], status
    assert 'drain_limit 1 s reached' in log, log          # the warning for people
    found = re.search(r'still expected: /truss/state: 1 publisher\(s\) left, (\d+) recorded, '
                      rf'last step (\d+) of {BURST}\b', log)
    assert found, log
    assert int(found.group(1)) == len(steps) and int(found.group(2)) == steps[-1]
