"""The closed loop over ROS 2: executables, lockstep determinism, realtime rates, parameters."""

import contextlib
import os
import subprocess
import sys
import time

from ament_index_python.packages import get_package_prefix
import numpy as np
import pytest

from conftest import PAPER_YAML, spin_until
from fuzzy_fl_controller.closed_loop import simulate
from fuzzy_fl_controller.tools.processes import find_executable
from fuzzy_fl_controller.scenario import load_scenario

# h = pi / 500 tau per plant step; this scale makes it 1 ms of wall time (plant at 1 kHz)
SECONDS_PER_TAU_1KHZ = 0.001 / (np.pi / 500.0)


def run_experiment(out, *args, timeout=600):
    cmd = [sys.executable, '-m', 'fuzzy_fl_controller.tools.run_experiment', '--params',
           PAPER_YAML, '--out', str(out), '--no-progress', *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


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
    result = run_experiment(tmp_path, '--mode', 'lockstep', '--periods', '10',
                            '--set', f"fuzzy_fl_controller.mode='{mode}'")
    assert result.returncode == 0, result.stderr
    ros = np.loadtxt(tmp_path / 'trajectory.csv', delimiter=',', skiprows=1)
    plant, controller, _ = load_scenario(PAPER_YAML, [f"fuzzy_fl_controller.mode='{mode}'"])
    ref = simulate(plant, controller, 10)
    assert ros.shape == (20000, 4)
    assert np.max(np.abs(ros[:, 1] - ref.x)) <= 1e-9
    assert np.max(np.abs(ros[:, 2] - ref.x_dot)) <= 1e-9
    assert np.max(np.abs(ros[:, 3] - ref.force)) <= 1e-9
    plant_log = (tmp_path / 'truss_plant.log').read_text()
    assert 'commands_applied 4000' in plant_log and 'timeouts 0' in plant_log


def test_runner_rejects_an_inconsistent_parameter_set_before_starting(tmp_path):
    result = run_experiment(tmp_path, '--periods', '1',
                            '--set', 'truss_plant.plant_rate_factor=999.0')
    assert result.returncode == 2
    assert 'plant_rate_factor / control_rate_factor = 999 / 200' in result.stderr
    assert not (tmp_path / 'truss_plant.log').exists()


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
    """A 1000-period lockstep run_experiment in the background; killed if still running."""
    cmd = [sys.executable, '-m', 'fuzzy_fl_controller.tools.run_experiment', '--params',
           PAPER_YAML, '--out', str(tmp_path), '--no-progress', '--periods', '1000']
    runner = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              stdin=subprocess.DEVNULL)
    try:
        yield runner
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.wait(30)


def test_runner_names_the_process_that_failed(tmp_path):
    with long_run(tmp_path) as runner:
        victim = _child_pid(runner.pid, 'controller_node', 30)
        assert victim is not None
        time.sleep(2.0)                      # mid-run
        os.kill(victim, 9)
        _, err = runner.communicate(timeout=60)
    assert runner.returncode == 1
    assert 'FAILED: fuzzy_fl_controller exited early with code -9' in err


def test_runner_stops_everything_on_sigint(tmp_path):
    with long_run(tmp_path) as runner:
        plant = _child_pid(runner.pid, 'plant_node', 30)
        assert plant is not None
        time.sleep(2.0)
        runner.send_signal(2)
        _, err = runner.communicate(timeout=60)
    assert 'FAILED: interrupted' in err and runner.returncode == 1
    assert subprocess.run(['ps', '-p', str(plant)], capture_output=True).returncode == 1
    assert 'shutting down' in (tmp_path / 'truss_plant.log').read_text()
    assert (tmp_path / 'trajectory.csv').exists()


def test_realtime_rates_hold_within_two_percent(ros_node, node_processes, tmp_path):
    from truss_msgs.msg import ForceCommand, TrussState
    from truss_plant.topics import COMMAND_TOPIC, LOOP_QOS, STATE_TOPIC
    args = ['--params-file', PAPER_YAML, '-p', 'time_mode:=realtime',
            '-p', f'seconds_per_tau:={SECONDS_PER_TAU_1KHZ!r}']
    arrivals = {'state': [], 'command': []}
    ros_node.create_subscription(TrussState, STATE_TOPIC,
                                 lambda m: arrivals['state'].append(time.monotonic()), LOOP_QOS)
    ros_node.create_subscription(ForceCommand, COMMAND_TOPIC,
                                 lambda m: arrivals['command'].append(time.monotonic()),
                                 LOOP_QOS)
    node_processes('fuzzy_fl_controller', 'controller_node', *args)
    node_processes('truss_plant', 'plant_node', *args, '-p', 'expected_subscribers:=2')
    assert spin_until(ros_node, lambda: len(arrivals['command']) > 200, 20.0)
    t0 = time.monotonic() + 0.5          # past start-up, then a 5 s window
    spin_until(ros_node, lambda: time.monotonic() > t0 + 5.2, 10.0)
    for topic, nominal in (('state', 1000.0), ('command', 200.0)):
        t = np.array(arrivals[topic])
        count = np.count_nonzero((t >= t0) & (t < t0 + 5.0))
        assert count / 5.0 == pytest.approx(nominal, rel=0.02), topic


def _fifo_priorities(pid: int) -> list:
    """rt priorities of the threads of process ``pid`` under SCHED_FIFO (/proc stat fields 40
    and 41: rt_priority, policy 1), highest first."""
    found = []
    for tid in os.listdir(f'/proc/{pid}/task'):
        with open(f'/proc/{pid}/task/{tid}/stat', encoding='ascii') as f:
            fields = f.read().rsplit(')', 1)[1].split()
        if fields[38] == '1':
            found.append(int(fields[37]))
    return sorted(found, reverse=True)


@pytest.mark.skipif(not hasattr(os, 'sched_setscheduler'), reason='Linux scheduling API')
def test_realtime_loops_run_under_sched_fifo_at_thread_priority(ros_node, node_processes):
    """thread_priority P > 0 puts each node's loop thread under SCHED_FIFO at P and its
    executor's threads at P - 1 (where the OS allows it; else the node warns), 0 none;
    either way the loop runs."""
    from truss_msgs.msg import ForceCommand
    from truss_plant.rate_loop import set_thread_priority
    from truss_plant.topics import COMMAND_TOPIC, LOOP_QOS
    allowed = set_thread_priority(1) is None
    if allowed:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    args = ['--params-file', PAPER_YAML, '-p', 'time_mode:=realtime']
    commands = []
    ros_node.create_subscription(ForceCommand, COMMAND_TOPIC, commands.append, LOOP_QOS)
    for priority, fifo in ((50, allowed), (0, False)):
        commands.clear()
        controller = node_processes('fuzzy_fl_controller', 'controller_node', *args,
                                    '-p', f'thread_priority:={priority}',
                                    name=f'controller_{priority}')
        plant = node_processes('truss_plant', 'plant_node', *args, '-p',
                               f'thread_priority:={priority}',
                               name=f'plant_{priority}')
        assert spin_until(ros_node, lambda: len(commands) > 20, 20.0), plant.log_tail()
        for proc in (plant, controller):
            found = _fifo_priorities(proc.process.pid)
            if fifo:      # the loop at P; the executor's thread (and any it starts) at P - 1
                assert found[:2] == [50, 49] and set(found[1:]) == {49}, found
            else:
                assert found == [], found
            if priority and not allowed:
                assert 'SCHED_FIFO refused' in proc.log_tail(), proc.log_tail()
        assert plant.stop() == 0 and controller.stop() == 0


def _call_set_parameters(node, target, parameters):
    from rcl_interfaces.srv import SetParameters
    client = node.create_client(SetParameters, f'/{target}/set_parameters')
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(SetParameters.Request(
        parameters=[p.to_parameter_msg() for p in parameters]))
    assert spin_until(node, future.done, 10.0)
    return future.result().results


def test_parameters_from_file_and_changes_at_run_time(ros_node, node_processes, tmp_path):
    from rclpy.parameter import Parameter
    from truss_msgs.msg import ControllerStatus, ForceCommand, TrussState
    from truss_plant.topics import COMMAND_TOPIC, LOOP_QOS, STATE_TOPIC, STATUS_QOS, STATUS_TOPIC
    params = tmp_path / 'controller.yaml'
    params.write_text('fuzzy_fl_controller:\n  ros__parameters:\n'
                      '    mode: fl\n    lambda: 0.8\n    x_desired: [0.5, 0.0]\n')
    node_processes('fuzzy_fl_controller', 'controller_node', '--params-file', str(params))
    statuses = []
    ros_node.create_subscription(ControllerStatus, STATUS_TOPIC, statuses.append, STATUS_QOS)
    # the controller answers once its command topic has a subscriber (here: the probe)
    ros_node.create_subscription(ForceCommand, COMMAND_TOPIC, lambda m: None, LOOP_QOS)
    state_pub = ros_node.create_publisher(TrussState, STATE_TOPIC, LOOP_QOS)
    step = [0]

    def request():
        step[0] += 5
        state_pub.publish(TrussState(step=step[0], x=0.6, x_dot=0.0, command_requested=True))

    assert spin_until(ros_node, lambda: state_pub.get_subscription_count() > 0, 10.0)
    request()
    assert spin_until(ros_node, lambda: statuses, 10.0)
    first = statuses[-1]
    assert first.mode == 'fl' and first.error == pytest.approx(0.1)      # from the file
    assert first.s == pytest.approx(0.8 ** 2 * 0.1)                      # lambda = 0.8

    ok = _call_set_parameters(ros_node, 'fuzzy_fl_controller',
                              [Parameter('mode', value='fuzzy'), Parameter('lambda', value=0.6)])
    assert all(r.successful for r in ok)
    n = len(statuses)
    request()
    assert spin_until(ros_node, lambda: len(statuses) > n, 10.0)
    assert statuses[-1].mode == 'fuzzy' and statuses[-1].s == pytest.approx(0.036)
    assert statuses[-1].disturbance_estimate != 0.0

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
    n = len(statuses)
    request()
    assert spin_until(ros_node, lambda: len(statuses) > n, 10.0)
    assert statuses[-1].s == pytest.approx(0.036)                         # still lambda 0.6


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
        assert plant is not None
        runner.kill()
        runner.wait(30)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and subprocess.run(
                ['ps', '-p', str(plant)], capture_output=True).returncode == 0:
            time.sleep(0.2)
    assert subprocess.run(['ps', '-p', str(plant)], capture_output=True).returncode == 1


def test_controller_follows_the_plants_clock_with_use_sim_time(ros_node, node_processes):
    """With use_sim_time the realtime controller runs on the plant's /clock: its commands are
    stamped in simulation time (tau * seconds_per_tau from 0), not wall time (the plant on
    use_sim_time too, so that its states share that time base)."""
    from truss_msgs.msg import ForceCommand, TrussState
    from truss_plant.topics import COMMAND_TOPIC, LOOP_QOS, STATE_TOPIC
    states, commands = [], []
    ros_node.create_subscription(TrussState, STATE_TOPIC, states.append, LOOP_QOS)
    ros_node.create_subscription(ForceCommand, COMMAND_TOPIC, commands.append, LOOP_QOS)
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
