"""The closed loop over ROS 2: executables, lockstep determinism, the runner, parameters.

The realtime loops' rates and priorities are in test_realtime_loops.py.
"""

import contextlib
import os
import subprocess
import time

from ament_index_python.packages import get_package_prefix
import numpy as np
import pytest

from conftest import (
    PAPER_YAML,
    run_experiment,
    spin_until,
    start_experiment,
    wait_for,
)
from fuzzy_fl_controller.core.closed_loop import simulate
from fuzzy_fl_controller.core.controller import Controller
from truss_runtime.processes import find_executable, status_path_for
from truss_runtime.status import read_status
from truss_studies.scenario import load_scenario


@pytest.mark.parametrize('package, executable', [('truss_plant', 'plant_node'),
                                                 ('fuzzy_fl_controller', 'controller_node')])
def test_executables_are_where_ros2_run_looks(package, executable):
    path = find_executable(package, executable)
    assert path == os.path.join(get_package_prefix(package), 'lib', package, executable)
    assert os.access(path, os.X_OK)


def test_missing_executable_is_named():
    with pytest.raises(FileNotFoundError, match="no executable 'nope' in package 'truss_plant'"):
        find_executable('truss_plant', 'nope')


@pytest.mark.parametrize('mode', ['fl', 'fuzzy'])
def test_lockstep_over_ros_reproduces_simulate(tmp_path, mode):
    result = run_experiment(tmp_path, mode='lockstep', periods=10,
                            overrides=[f"fuzzy_fl_controller.mode='{mode}'"])
    assert result.returncode == 0, result.stderr
    ros = np.loadtxt(tmp_path / 'trajectory.csv', delimiter=',', skiprows=1)
    plant, controller, _ = load_scenario(PAPER_YAML, [f"fuzzy_fl_controller.mode='{mode}'"])
    ref = simulate(plant, controller, 10)
    assert ros.shape == (20000, 4)
    assert np.max(np.abs(ros[:, 1] - ref.x)) <= 1e-9
    assert np.max(np.abs(ros[:, 2] - ref.x_dot)) <= 1e-9
    assert np.max(np.abs(ros[:, 3] - ref.force)) <= 1e-9
    counters = read_status(status_path_for(str(tmp_path / 'truss_plant.log')))['counters']
    assert counters['commands_applied'] == 4000 and counters['timeouts'] == 0, counters


@pytest.mark.parametrize('mode, extra', [('smc', []),
                                         ('pid', ['fuzzy_fl_controller.pid.ki=0.05']),
                                         ('fuzzy_smc', [])])
def test_lockstep_over_ros_is_the_offline_run_to_the_bit(tmp_path, mode, extra):
    """Check the peer laws over ROS: states, forces and statuses bit for bit simulate's.

    One short run per law (1 period, its integral gain on for pid); the recorded status at
    each control instant has the s and d_hat of the offline controller replayed on the states.
    """
    from truss_recording.parts import open_mcap
    from truss_studies.run_log import namespaced_topics, read_run
    overrides = [f"fuzzy_fl_controller.mode='{mode}'", *extra]
    result = run_experiment(tmp_path, mode='lockstep', periods=1, overrides=overrides)
    assert result.returncode == 0, result.stderr
    ros = np.loadtxt(tmp_path / 'trajectory.csv', delimiter=',', skiprows=1)
    plant, controller, _ = load_scenario(PAPER_YAML, overrides)
    ref = simulate(plant, controller, 1)
    assert ros.shape == (2000, 4)
    for column, offline in zip(ros.T, (ref.tau, ref.x, ref.x_dot, ref.force)):
        np.testing.assert_array_equal(column, offline)
    status = read_run(str(tmp_path / 'run.mcap')).status
    steps, first = np.unique(status['step'], return_index=True)
    assert steps.tolist() == list(range(0, 2000, 5))
    replay = Controller(controller.config)
    expected = [replay.compute(float(ref.x[k]), float(ref.x_dot[k])) for k in range(0, 2000, 5)]
    assert status['s'][first].tolist() == [out.s for out in expected]
    assert status['disturbance_estimate'][first].tolist() == \
        [out.disturbance_estimate for out in expected]
    assert status['force'][first].tolist() == [out.force for out in expected]
    terms = {msg.step: (tuple(msg.term_names), tuple(msg.terms)) for _, _, msg in
             open_mcap(str(tmp_path / 'run.mcap')).decoded_messages(namespaced_topics('/')[2:])}
    assert [terms[k] for k in range(0, 2000, 5)] == \
        [(out.term_names, out.terms) for out in expected]


def test_runner_rejects_an_inconsistent_parameter_set_before_starting(tmp_path):
    result = run_experiment(tmp_path, periods=1,
                            overrides=['truss_plant.plant_rate_factor=999.0'])
    assert result.returncode == 2
    assert 'plant_rate_factor / control_rate_factor = 999 / 200' in result.stderr
    assert not (tmp_path / 'truss_plant.log').exists()


def _gone(pid: int) -> bool:
    """Return True once process ``pid`` has ended.

    Ended means reaped: an orphan's parent here is pytest, the suite's subreaper (see
    conftest.py).
    """
    try:
        os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        pass
    return not os.path.exists(f'/proc/{pid}')


def _child_pid(parent, name, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        out = subprocess.run(['ps', '-ww', '-o', 'pid=,args=', '--ppid', str(parent)],
                             capture_output=True, text=True).stdout
        pids = [int(line.split()[0]) for line in out.splitlines() if name in line]
        if pids:
            return pids[0]
        time.sleep(0.1)
    return None


@contextlib.contextmanager
def long_run(tmp_path):
    """Run a 1000-period lockstep run_experiment in the background; kill it if still running."""
    runner = start_experiment(tmp_path, periods=1000)
    try:
        yield runner
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.wait(30)


def _wait_until_the_loop_steps(ros_node, runner):
    """Wait for the plant of ``runner`` to be up and stepping on commands.

    Its counters on /diagnostics show an applied command. (A probe on the loop's topics would
    count as one of the subscribers the plant waits for, and let it start before the
    recorder.)
    """
    from diagnostic_msgs.msg import DiagnosticArray
    applied = []

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name.endswith('truss_plant'):
                applied.extend(int(kv.value) for kv in status.values
                               if kv.key == 'commands_applied')
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    assert spin_until(ros_node, lambda: any(applied) or runner.poll() is not None, 60.0), \
        'no applied command on /diagnostics within 60 s of the runner\'s start'
    assert runner.poll() is None, runner.communicate()[1]


def test_runner_names_the_process_that_failed(ros_node, tmp_path):
    with long_run(tmp_path) as runner:
        victim = _child_pid(runner.pid, 'controller_node', 30)
        assert victim is not None, 'no controller_node child of the runner within 30 s'
        _wait_until_the_loop_steps(ros_node, runner)      # mid-run
        os.kill(victim, 9)
        _, err = runner.communicate(timeout=60)
    assert runner.returncode == 1
    assert 'FAILED: fuzzy_fl_controller exited early with code -9' in err


@pytest.mark.parametrize('signal_number', [2, 15])
def test_runner_stops_everything_on_sigint_and_sigterm(ros_node, tmp_path, signal_number):
    with long_run(tmp_path) as runner:
        plant = _child_pid(runner.pid, 'plant_node', 30)
        assert plant is not None, 'no plant_node child of the runner within 30 s'
        _wait_until_the_loop_steps(ros_node, runner)
        runner.send_signal(signal_number)
        _, err = runner.communicate(timeout=60)
    assert 'FAILED: interrupted' in err and runner.returncode == 1, err
    assert _gone(plant)
    assert read_status(status_path_for(str(tmp_path / 'truss_plant.log'))).get('final')
    recorded = np.loadtxt(tmp_path / 'trajectory.csv', delimiter=',', skiprows=1, ndmin=2)
    assert len(recorded) >= 1, 'no state recorded before the signal'


def _call_set_parameters(node, target, parameters):
    from lifecycle_client import set_parameters
    return set_parameters(node, target, parameters)


class LockstepRequester:
    """Plays the lockstep plant to a controller: publishes requests, collects the answers."""

    def __init__(self, ros_node):
        from truss_msgs.msg import ControllerStatus, ForceCommand, TrussState
        from truss_runtime.contract import COMMAND, LOOP_QOS, STATE, STATUS
        self.node = ros_node
        self.commands, self.statuses = [], []
        ros_node.create_subscription(ControllerStatus, STATUS.name, self.statuses.append,
                                     STATUS.qos)
        # the controller answers once its command topic has a subscriber (here: the probe)
        ros_node.create_subscription(ForceCommand, COMMAND.name, self.commands.append,
                                     LOOP_QOS)
        self.state_pub = ros_node.create_publisher(TrussState, STATE.name, LOOP_QOS)
        self.message = TrussState
        self.step = 0
        assert spin_until(ros_node, lambda: self.state_pub.get_subscription_count() > 0,
                          15.0), 'the controller did not subscribe to the states in 15 s'

    def request(self, x, x_dot=0.0, step=None):
        """Request a command for (x, x_dot) at a new step (or ``step``); (command, status)."""
        if step is None:
            self.step += 5
            step = self.step
        n, m = len(self.commands), len(self.statuses)
        self.state_pub.publish(self.message(step=step, x=x, x_dot=x_dot,
                                            command_requested=True))
        assert spin_until(self.node, lambda: len(self.commands) > n, 10.0), \
            f'no command for the request of step {step} within 10 s'
        assert self.commands[-1].step == step
        if not spin_until(self.node, lambda: len(self.statuses) > m, 2.0):
            return self.commands[-1], None
        assert self.statuses[-1].step == step
        return self.commands[-1], self.statuses[-1]


def test_parameters_from_file_and_changes_at_run_time(ros_node, node_processes, tmp_path):
    """Check that each answer is the core's for the parameters of the moment.

    Each answer is the core's (control_law) for the parameters of the moment: from the file,
    after valid changes; refused changes leave them as they were.
    """
    from rclpy.parameter import Parameter
    params = tmp_path / 'controller.yaml'
    params.write_text('fuzzy_fl_controller:\n  ros__parameters:\n'
                      '    mode: fl\n    lambda: 0.8\n    x_desired: [0.5, 0.0]\n')
    node_processes('fuzzy_fl_controller', 'controller_node', '--params-file', str(params))
    core = Controller.from_dict({'mode': 'fl', 'lambda': 0.8,
                                                 'x_desired': [0.5, 0.0]})
    loop = LockstepRequester(ros_node)

    def answer_is_the_cores(x, x_dot=0.0):
        command, status = loop.request(x, x_dot)
        expected = core.compute(x, x_dot)
        assert command.force == pytest.approx(expected.force, rel=1e-12, abs=1e-15)
        assert status.force == command.force
        assert status.disturbance_estimate == pytest.approx(
            expected.disturbance_estimate, rel=1e-12, abs=1e-15)
        assert status.s == pytest.approx(expected.s, rel=1e-12)
        return status

    first = answer_is_the_cores(0.6)
    assert first.mode == 'fl' and first.error == pytest.approx(0.1)      # from the file
    assert first.s == pytest.approx(0.8 ** 2 * 0.1)                      # lambda = 0.8
    assert first.disturbance_estimate == 0.0                              # fl: no d_hat

    ok = _call_set_parameters(ros_node, 'fuzzy_fl_controller',
                              [Parameter('mode', value='fuzzy'), Parameter('lambda', value=0.6)])
    assert all(r.successful for r in ok)
    core.reconfigure(**{'mode': 'fuzzy', 'lambda': 0.6})
    status = answer_is_the_cores(0.6)
    assert status.mode == 'fuzzy' and status.s == pytest.approx(0.036)
    assert status.disturbance_estimate != 0.0

    bad = _call_set_parameters(ros_node, 'fuzzy_fl_controller', [Parameter('lambda', value=-1.0)])
    assert not bad[0].successful and "'lambda' = -1.0" in bad[0].reason
    bad = _call_set_parameters(ros_node, 'fuzzy_fl_controller',
                               [Parameter('fuzzy_outputs', value=[0.1, 0.2])])
    assert not bad[0].successful and 'one output per centre' in bad[0].reason
    bad = _call_set_parameters(ros_node, 'fuzzy_fl_controller',
                               [Parameter('alpha2_hat', value=90.0)])
    # needs a reconfiguration (lifecycle): refused while active, with the reason
    assert not bad[0].successful and 'needs a reconfiguration' in bad[0].reason \
        and 'active' in bad[0].reason
    assert answer_is_the_cores(0.6).s == pytest.approx(0.036)            # still lambda 0.6


def test_valid_changes_of_outputs_bounds_and_limit_change_the_force(ros_node, node_processes):
    """Check that valid changes of fuzzy_outputs, force_limit and state_bounds act at once.

    fuzzy_outputs, force_limit and state_bounds changed at run time: each next force is the
    core's for the new values, and differs from the one before.
    """
    from rclpy.parameter import Parameter
    node_processes('fuzzy_fl_controller', 'controller_node', '--params-file', PAPER_YAML)
    core = load_scenario(PAPER_YAML, [])[1]
    loop = LockstepRequester(ros_node)
    x = core.config.x_desired[0] + 0.03                   # inside the rules' support
    before, status = loop.request(x)
    assert before.force == pytest.approx(core.compute(x, 0.0).force, rel=1e-12)

    def change(name, value):
        result = _call_set_parameters(ros_node, 'fuzzy_fl_controller',
                                      [Parameter(name, value=value)])
        assert result[0].successful, result[0].reason

    outputs = [0.5 * d for d in core.config.fuzzy_outputs]
    change('fuzzy_outputs', outputs)
    core.reconfigure(fuzzy_outputs=tuple(outputs))
    expected = core.compute(x, 0.0)
    after, status = loop.request(x)
    assert after.force == pytest.approx(expected.force, rel=1e-12) and after.force != before.force
    assert status.disturbance_estimate == pytest.approx(expected.disturbance_estimate, rel=1e-12)
    assert list(status.rule_outputs) == pytest.approx(outputs)

    limit = abs(after.force) / 2
    change('force_limit', limit)
    after, status = loop.request(x)
    assert abs(after.force) == pytest.approx(limit) and status.saturated

    change('state_bounds', [-1.5, x - 0.01, -20.0, 20.0])     # x is now out of bounds
    after, status = loop.request(x)
    assert after.force == 0.0 and status.fault == 'state_out_of_bounds'


def test_adaptive_mode_adapts_once_per_request_over_ros(ros_node, node_processes):
    """Check that adaptive mode adapts once per request over ROS.

    Adaptive mode (eq. of the adaptive law): a repeated request for a step gets the same
    command without adapting again, so each answer equals the core's after one update per
    step.
    """
    from rclpy.parameter import Parameter
    node_processes('fuzzy_fl_controller', 'controller_node', '--params-file', PAPER_YAML)
    core = load_scenario(PAPER_YAML, ["fuzzy_fl_controller.mode='adaptive'"])[1]
    loop = LockstepRequester(ros_node)
    ok = _call_set_parameters(ros_node, 'fuzzy_fl_controller',
                              [Parameter('mode', value='adaptive')])
    assert ok[0].successful, ok[0].reason
    x_d = core.config.x_desired[0]
    # small errors: each update stays well inside the projection bound, so a second update
    # on one state would show in the next answer
    for k, (x, x_dot) in enumerate(((x_d + 0.01, 0.0), (x_d + 0.02, 0.0), (x_d - 0.01, 0.0))):
        command, status = loop.request(x, x_dot)
        expected = core.compute(x, x_dot)
        assert command.force == pytest.approx(expected.force, rel=1e-12), k
        assert list(status.rule_outputs) == pytest.approx(list(expected.rule_outputs),
                                                          rel=1e-12, abs=1e-15), k
        repeated, none = loop.request(x, x_dot, step=command.step)   # the plant asks again
        assert repeated.force == command.force and none is None      # no new sample
    assert any(d != 0.0 for d in core.law.outputs)              # it did adapt
    assert max(abs(d) for d in core.law.outputs) < core.config.output_bound / 2


@pytest.mark.parametrize('package, executable, param, value, pattern', [
    ('fuzzy_fl_controller', 'controller_node', 'lambda', '-1.0', "'lambda' = -1.0"),
    ('fuzzy_fl_controller', 'controller_node', 'lamda', '0.5', "unknown parameter 'lamda'"),
    ('truss_plant', 'plant_node', 'time_mode', 'fast', "'time_mode' = 'fast'"),
    ('truss_plant', 'plant_node', 'command_timeout', '0.0', "'command_timeout' = 0.0"),
    ('truss_plant', 'driver_node', 'sensor_noise', '[-0.1, 0.0]', "'sensor_noise'"),
    ('truss_plant', 'plant_node', 'sensor_noise', '[0.1, 0.0]',
     "unknown parameter 'sensor_noise'"),
    ('fuzzy_fl_controller', 'controller_node', 'state_bounds', '[1.0, -1.0, -5.0, 5.0]',
     'x_min < x_max'),
])
def test_bad_parameter_stops_the_node_with_a_reason(tmp_path, package, executable, param,
                                                    value, pattern):
    params = tmp_path / 'bad.yaml'
    node = 'truss_plant' if package == 'truss_plant' else 'fuzzy_fl_controller'
    params.write_text(f'{node}:\n  ros__parameters:\n    {param}: {value}\n')
    result = subprocess.run([find_executable(package, executable), '--ros-args',
                             '--params-file', str(params)],
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert pattern in result.stderr + result.stdout


@pytest.mark.parametrize('content', ['fuzzy_fl_controller:\n  ros__parameters:\n    mode: [fl\n',
                                     None])
def test_unreadable_parameter_file_stops_the_node_with_a_reason(tmp_path, content):
    params = tmp_path / 'broken.yaml'
    if content is not None:
        params.write_text(content)
    result = subprocess.run([find_executable('fuzzy_fl_controller', 'controller_node'),
                             '--ros-args', '--params-file', str(params)],
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert 'cannot start' in result.stderr and str(params) in result.stderr
    assert 'Traceback' not in result.stderr


def test_a_killed_runner_leaves_no_orphan_nodes(tmp_path):
    with long_run(tmp_path) as runner:
        plant = _child_pid(runner.pid, 'plant_node', 30)
        assert plant is not None, 'no plant_node child of the runner within 30 s'
        runner.kill()
        runner.wait(30)
        wait_for(lambda: _gone(plant), 15.0, 'the plant ended after its runner was SIGKILLed')


def test_controller_follows_the_plants_clock_with_use_sim_time(ros_node, node_processes):
    """Check that with use_sim_time the controller follows the plant's /clock.

    With use_sim_time the realtime controller runs on the plant's /clock: its commands are
    stamped in simulation time (tau * seconds_per_tau from 0), not wall time (the plant on
    use_sim_time too, so that its states share that time base).
    """
    from truss_msgs.msg import ForceCommand, TrussState
    from truss_runtime.contract import COMMAND, LOOP_QOS, STATE
    states, commands = [], []
    ros_node.create_subscription(TrussState, STATE.name, states.append, LOOP_QOS)
    ros_node.create_subscription(ForceCommand, COMMAND.name, commands.append, LOOP_QOS)
    realtime = ('--params-file', PAPER_YAML, '-p', 'time_mode:=realtime')
    node_processes('fuzzy_fl_controller', 'controller_node', *realtime,
                   '-p', 'use_sim_time:=true')
    node_processes('truss_plant', 'plant_node', *realtime, '-p', 'expected_subscribers:=2',
                   '-p', 'use_sim_time:=true')
    assert spin_until(ros_node, lambda: len(commands) > 50, 30.0)

    def seconds(stamp):
        return stamp.sec + 1e-9 * stamp.nanosec
    newest_state = max(seconds(s.header.stamp) for s in states)
    for cmd in commands[-20:]:
        assert 0.0 < seconds(cmd.header.stamp) <= newest_state + 1e-6   # simulation time
    control_period = np.pi / 100.0              # tau, at seconds_per_tau = 1
    stamps = np.array([seconds(c.header.stamp) for c in commands[-30:]])
    assert np.median(np.diff(stamps)) == pytest.approx(control_period, rel=0.05)
