"""Faults survived: signals mid-callback, killed processes, bad messages."""

import math
import signal
import time

import numpy as np

from conftest import PAPER_YAML, spin_until


def test_sigint_while_messages_flood_in_exits_cleanly(ros_node, node_processes):
    """A signal arriving inside a subscription's message conversion must not crash the node.

    A KeyboardInterrupt raised by SIGINT inside rclpy's C conversion of a TrussState would
    surface as a RuntimeError and exit code 1. Eight controllers, each stopped while a few
    thousand states per second arrive, must all exit with 0.
    """
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    from truss_msgs.msg import TrussState
    from truss_runtime.contract import LOOP_QOS, STATE
    state_pub = ros_node.create_publisher(TrussState, STATE.name, LOOP_QOS)
    for trial in range(8):
        proc = node_processes('fuzzy_fl_controller', 'controller_node', '--params-file',
                              PAPER_YAML, '-p', 'time_mode:=realtime',
                              name=f'controller_{trial}')
        assert spin_until(ros_node, lambda: state_pub.get_subscription_count() > 0, 15.0)
        step = 0
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            try:
                for _ in range(50):
                    step += 1
                    state_pub.publish(TrussState(step=step, x=0.3, x_dot=0.0))
            except _rclpy.RCLError:     # keep-all history full: the reader is behind
                pass
            ros_node.executor_for_test.spin_once(timeout_sec=0.0)
        code = proc.stop()
        assert code == 0, f'trial {trial}: exit {code}\n{proc.log_tail()}'
        assert spin_until(ros_node, lambda: state_pub.get_subscription_count() == 0, 10.0)


def _diagnostics(ros_node, node_name):
    """Return a callable giving the newest counters that ``node_name`` put on /diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray
    latest = {}

    def on_msg(msg):
        for status in msg.status:
            if status.name.endswith(node_name):
                latest.clear()
                latest.update({kv.key: kv.value for kv in status.values},
                              _level=status.level)
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', on_msg, 10)
    return lambda: latest


def _kill9(proc):
    proc.process.send_signal(signal.SIGKILL)
    proc.process.wait(10)
    proc.expected_exit_code = -signal.SIGKILL       # for the node_processes teardown


def _plant_tau(proc) -> float:
    """Return the plant's tau as its status file last reported it (0 before)."""
    return (proc.status().get('progress') or {}).get('tau', 0.0)


def test_killed_controller_plant_goes_on_safely_and_a_new_controller_takes_over(
        ros_node, node_processes, tmp_path):
    """Check that the plant goes on safely without its controller and a new one takes over.

    kill -9 of the controller mid-run (lockstep, recorded): the plant times out at each
    control instant and goes on with safe_force, the killed controller leaves the graph
    within the participant lease of config/fastdds_profiles.xml (4 s; until then its reader
    holds back the plant's states), the recorder keeps every state, and a restarted
    controller takes over; the loop converges to x_d again.

    lockstep_timeout is 0.2 s: ten times a loaded machine's usual hiccup, so that the live
    controller's late answers do not count as timeouts.
    """
    from truss_runtime.contract import STATE
    from truss_studies.run_log import read_run
    periods = 8                                   # of 4 pi each, 2000 plant steps each
    out = tmp_path / 'run.mcap'
    recorder = node_processes('truss_recording', 'recorder_node', '-p', f'output:={out}',
                              '-p', f'last_step:={periods * 2000 - 1}')   # as the runner does
    controller_args = ('--params-file', PAPER_YAML, '-p', 'expected_subscribers:=2')
    controller = node_processes('fuzzy_fl_controller', 'controller_node', *controller_args,
                                name='controller_1')
    plant = node_processes('truss_plant', 'plant_node', '--params-file', PAPER_YAML,
                           '-p', f'periods:={periods}.0', '-p', 'shutdown_when_done:=true',
                           '-p', 'expected_subscribers:=2', '-p', 'lockstep_timeout:=0.2')
    plant_counters = _diagnostics(ros_node, 'truss_plant')
    deadline = time.monotonic() + 120
    while _plant_tau(plant) < 25.0:               # 4 periods: the error has settled
        assert time.monotonic() < deadline and plant.poll() is None, plant.log_tail()
        ros_node.executor_for_test.spin_once(timeout_sec=0.05)
    # controller and recorder, once this probe's own discovery has seen both
    assert spin_until(ros_node, lambda: ros_node.count_subscribers(STATE.name) == 2, 10.0), \
        f'{ros_node.count_subscribers(STATE.name)} subscribers of the states, not 2'
    _kill9(controller)
    killed = time.monotonic()
    # 12 control instants with safe_force, as the plant reports them on /diagnostics
    assert spin_until(ros_node, lambda: int(plant_counters().get('timeouts', 0)) >= 12, 60.0), \
        f'fewer than 12 timeouts on /diagnostics within 60 s of the kill: {plant_counters()}'
    # gone within 12 s of the kill (Fast DDS's default lease would keep it for 20 s)
    assert spin_until(ros_node, lambda: ros_node.count_subscribers(STATE.name) == 1,
                      max(0.0, killed + 12.0 - time.monotonic())), \
        'the killed controller was still a subscriber of the states 12 s after its kill'
    tau_during_outage = _plant_tau(plant)
    node_processes('fuzzy_fl_controller', 'controller_node', *controller_args,
                   name='controller_2')
    while plant.poll() is None:
        assert time.monotonic() < deadline, plant.log_tail()
        time.sleep(0.1)
    assert plant.poll() == 0, plant.log_tail()
    status = plant.status()
    assert status['run_complete']['steps'] == periods * 2000 - 1, status
    timeouts = status['counters']['timeouts']
    assert timeouts >= 12, status
    # the plant exits only once the recorder acknowledged every state (ack_timeout)
    assert status['acknowledged'] is True, plant.log_tail()
    assert recorder.stop() == 0, recorder.log_tail()
    log = read_run(str(out))
    steps = np.sort(log.states['step'])
    assert np.array_equal(steps, np.arange(periods * 2000)), 'the recorder missed states'
    traj = log.trajectory()
    outage = (traj.force == 0.0) & (traj.tau > 25.0)
    assert outage.sum() >= 5 * timeouts - 5       # safe_force held over each timed-out step
    assert tau_during_outage < periods * 4 * np.pi - 10
    last_period = traj.tau > traj.tau[-1] - 4 * np.pi
    assert np.max(np.abs(traj.x[last_period] - 0.68)) < 0.01   # converged again


def test_killed_plant_controller_goes_safe_and_recovers_with_a_new_plant(
        ros_node, node_processes):
    """Check that the controller goes safe without its plant and recovers with a new one.

    kill -9 of the plant (realtime): the controller publishes the safe command (zero
    force, fault 'state_stale') and controls again when a new plant publishes.
    """
    from truss_msgs.msg import ControllerStatus
    from truss_runtime.contract import STATUS
    statuses = []
    ros_node.create_subscription(ControllerStatus, STATUS.name, statuses.append, STATUS.qos)
    realtime = ('--params-file', PAPER_YAML, '-p', 'time_mode:=realtime')
    node_processes('fuzzy_fl_controller', 'controller_node', *realtime,
                   '-p', 'state_timeout:=0.2')
    plant_args = (*realtime, '-p', 'expected_subscribers:=1')
    plant = node_processes('truss_plant', 'plant_node', *plant_args, name='plant_1')

    def last_n(n, pred):
        return len(statuses) >= n and all(pred(s) for s in statuses[-n:])

    assert spin_until(ros_node, lambda: last_n(10, lambda s: s.fault == '' and s.force != 0),
                      20.0)
    _kill9(plant)
    assert spin_until(ros_node, lambda: last_n(5, lambda s: s.fault == 'state_stale'), 5.0)
    assert all(s.force == 0.0 for s in statuses[-5:])
    stale_since = len(statuses)
    node_processes('truss_plant', 'plant_node', *plant_args, name='plant_2')
    assert spin_until(ros_node, lambda: last_n(10, lambda s: s.fault == '' and s.force != 0),
                      20.0)
    assert any(s.fault == 'state_stale' for s in statuses[stale_since - 5:])
    assert all(math.isfinite(s.force) for s in statuses)


def test_bad_states_are_rejected_counted_and_answered_safely(ros_node, node_processes):
    """Check that bad states are rejected, counted and answered with the safe command.

    Injected states (NaN, +-Inf, huge, repeated and old steps, a burst): the lockstep
    controller answers each request with a finite force, the bad ones with the safe
    command and a fault, ignores old steps, and counts everything on /diagnostics.
    """
    from truss_msgs.msg import ControllerStatus, ForceCommand, TrussState
    from truss_runtime.contract import COMMAND, LOOP_QOS, STATE, STATUS
    commands, statuses = [], []
    ros_node.create_subscription(ForceCommand, COMMAND.name, commands.append, LOOP_QOS)
    ros_node.create_subscription(ControllerStatus, STATUS.name, statuses.append, STATUS.qos)
    counters = _diagnostics(ros_node, 'fuzzy_fl_controller')
    state_pub = ros_node.create_publisher(TrussState, STATE.name, LOOP_QOS)
    # state_timeout far above the test's pauses: an older state within it is out of order
    # (after it, a restarted plant), however slowly this loaded machine runs the test
    controller = node_processes('fuzzy_fl_controller', 'controller_node', '--params-file',
                                PAPER_YAML, '-p', 'state_timeout:=30.0')
    assert spin_until(ros_node, lambda: state_pub.get_subscription_count() > 0, 15.0)

    def request(step, x, x_dot=0.0, sec=None, wait=3.0, status=True):
        """Publish a request; True if a command (and a status) came within ``wait`` s."""
        msg = TrussState(step=step, x=x, x_dot=x_dot, command_requested=True)
        msg.header.stamp.sec = step if sec is None else sec
        n, m = len(commands), len(statuses)
        state_pub.publish(msg)
        return spin_until(ros_node, lambda: len(commands) > n and (
            not status or len(statuses) > m), wait)

    inf, nan = float('inf'), float('nan')
    assert request(5, 0.6)
    bad = [(10, nan, 0.0), (15, inf, 0.0), (20, -inf, 0.0), (25, 0.6, nan), (30, 1e300, 0.0),
           (35, 0.6, -1e9), (40, 5.0, 0.0)]
    for step, x, v in bad:
        assert request(step, x, v), f'no answer for step {step}'
        assert commands[-1].step == step and commands[-1].force == 0.0
        assert statuses[-1].fault in ('state_non_finite', 'state_out_of_bounds')
    assert request(45, 0.6)
    assert statuses[-1].fault == '' and commands[-1].force != 0.0
    assert request(45, 0.6, status=False)                          # repeated step: the same
    assert commands[-1].force == commands[-2].force and len(statuses) == len(commands) - 1
    assert not request(44, 0.6, wait=0.3)                          # older step: ignored
    assert not request(50, 0.6, sec=1, wait=0.3)                   # older stamp: ignored
    for k in range(100, 2100, 2):               # a burst (the newest state is kept: depth 1)
        for step, x in ((k, nan), (k + 1, 0.6 + 1e-7 * k)):
            msg = TrussState(step=step, x=x, command_requested=True)
            msg.header.stamp.sec = step
            state_pub.publish(msg)
        if k % 100 == 0:
            ros_node.executor_for_test.spin_once(timeout_sec=0.0)
    assert spin_until(ros_node, lambda: commands and commands[-1].step == 2099, 20.0)
    assert spin_until(ros_node, lambda: statuses and statuses[-1].step == 2099, 5.0)
    assert statuses[-1].fault == '' and commands[-1].force != 0.0
    assert all(math.isfinite(c.force) for c in commands)
    assert all(math.isfinite(v) for s in statuses
               for v in (s.force, s.error, s.s, s.disturbance_estimate))
    assert spin_until(ros_node, lambda: counters().get('states_out_of_bounds') == '3', 5.0), \
        counters()
    assert int(counters()['states_non_finite']) >= 4
    assert counters()['states_out_of_order'] == '2'
    assert int(counters()['safe_commands']) >= 7
    assert controller.poll() is None


def test_bad_commands_are_rejected_counted_and_the_plant_stays_finite(
        ros_node, node_processes):
    """Check that bad commands are rejected and counted, and the plant stays finite.

    Injected commands (NaN, +-Inf, huge, wrong and repeated steps, a burst) to the
    lockstep plant: only the valid answer advances it, its states stay finite, every
    rejected command is counted on /diagnostics.
    """
    from diagnostic_msgs.msg import DiagnosticStatus

    from truss_msgs.msg import ForceCommand, TrussState
    from truss_runtime.contract import COMMAND, LOOP_QOS, STATE
    states = []
    ros_node.create_subscription(TrussState, STATE.name, states.append, LOOP_QOS)
    counters = _diagnostics(ros_node, 'truss_plant')
    command_pub = ros_node.create_publisher(ForceCommand, COMMAND.name, LOOP_QOS)
    plant = node_processes('truss_plant', 'plant_node', '--params-file', PAPER_YAML,
                           '-p', 'expected_subscribers:=1', '-p', 'lockstep_timeout:=30.0')
    assert spin_until(ros_node, lambda: states, 15.0)
    assert states[-1].step == 0 and states[-1].command_requested

    def send(step, force, wait=0.3):
        command_pub.publish(ForceCommand(step=step, force=force))
        spin_until(ros_node, lambda: False, wait)

    for force in (float('nan'), float('inf'), float('-inf'), 1e12, -101.0):
        send(0, force)
    send(3, 0.5)                                     # wrong step
    assert len(states) == 1, 'a rejected command advanced the plant'
    send(0, 0.5)
    assert spin_until(ros_node, lambda: len(states) == 6, 5.0)
    assert [s.step for s in states] == list(range(6))
    assert all(s.force == 0.5 for s in states[1:])
    send(0, 0.7)                                     # repeated step: already answered
    for k in range(2000):                            # burst of stale and bad commands
        command_pub.publish(ForceCommand(step=k % 5, force=float('nan') if k % 2 else 1.0))
    send(5, 0.1, wait=1.0)
    assert spin_until(ros_node, lambda: len(states) >= 11, 5.0)
    assert all(s.force == 0.1 for s in states[6:11])
    assert all(math.isfinite(v) for s in states for v in (s.x, s.x_dot, s.force))
    assert spin_until(ros_node, lambda: counters().get('commands_invalid') == '1005', 5.0), \
        counters()
    assert int(counters()['commands_ignored']) >= 1002       # wrong, repeated, stale burst
    assert counters()['_level'] == DiagnosticStatus.WARN     # faults were counted
    assert plant.poll() is None


def test_realtime_plant_applies_safe_force_while_commands_are_stale(ros_node, node_processes):
    """Check that a realtime plant applies safe_force while the commands are stale.

    kill -9 of the controller in realtime: within command_timeout the plant applies
    safe_force and keeps publishing; commands of a restarted controller apply again.
    """
    from truss_msgs.msg import TrussState
    from truss_runtime.contract import LOOP_QOS, STATE
    states = []
    ros_node.create_subscription(TrussState, STATE.name, states.append, LOOP_QOS)
    realtime = ('--params-file', PAPER_YAML, '-p', 'time_mode:=realtime')
    controller = node_processes('fuzzy_fl_controller', 'controller_node', *realtime,
                                name='controller_1')
    node_processes('truss_plant', 'plant_node', *realtime, '-p', 'expected_subscribers:=2',
                   '-p', 'safe_force:=0.0123', '-p', 'command_timeout:=0.2')
    safe = 0.0123

    def recent(n, pred):
        return len(states) >= n and all(pred(s.force) for s in states[-n:])

    assert spin_until(ros_node, lambda: recent(50, lambda f: f != safe), 20.0)
    _kill9(controller)
    killed_at = len(states)
    assert spin_until(ros_node, lambda: recent(50, lambda f: f == safe), 5.0)
    # the plant went on publishing through the outage, step after step
    steps = [s.step for s in states[killed_at - 10:]]
    assert steps == list(range(steps[0], steps[0] + len(steps)))
    stale_after = next(i for i in range(killed_at, len(states)) if states[i].force == safe)
    assert (stale_after - killed_at) * np.pi / 500 < 0.2 + 0.3   # tau = wall s here
    node_processes('fuzzy_fl_controller', 'controller_node', *realtime, name='controller_2')
    assert spin_until(ros_node, lambda: recent(50, lambda f: f != safe), 20.0)
    assert all(math.isfinite(s.x) for s in states)
