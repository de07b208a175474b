"""Parameters changed at run time take effect; the driver refuses lockstep with hardware.

The parameters: the plant's lockstep_timeout, safe_force and command_timeout, and a realtime
controller's law.
"""

import time

import pytest

from conftest import PAPER_YAML, spin_until, wait_for
from truss_studies.scenario import load_scenario


def _set(ros_node, target, **values):
    """Set parameters of node ``target`` over its service; fail naming a refusal."""
    from lifecycle_client import set_parameters
    from rclpy.parameter import Parameter
    results = set_parameters(ros_node, target, [Parameter(k, value=v) for k, v in values.items()])
    for name, result in zip(values, results):
        assert result.successful, f'{name}: {result.reason}'


def test_lockstep_plant_takes_new_lockstep_timeout_and_safe_force(ros_node, node_processes):
    """Check that a lockstep plant takes a new lockstep_timeout and safe_force at run time.

    Started with a 30 s lockstep_timeout and safe_force 0, changed to 0.3 s and 0.0123: the
    next unanswered request times out after 0.3 s and the plant goes on with 0.0123.
    """
    from truss_msgs.msg import ForceCommand, TrussState
    from truss_runtime.contract import COMMAND, LOOP_QOS, STATE
    states = []
    ros_node.create_subscription(TrussState, STATE.name, states.append, LOOP_QOS)
    command_pub = ros_node.create_publisher(ForceCommand, COMMAND.name, LOOP_QOS)
    plant = node_processes('truss_plant', 'plant_node', '--params-file', PAPER_YAML,
                           '-p', 'expected_subscribers:=1', '-p', 'lockstep_timeout:=30.0',
                           '-p', 'safe_force:=0.0')
    assert spin_until(ros_node, lambda: states, 15.0), 'no first state within 15 s'
    assert states[-1].step == 0 and states[-1].command_requested
    _set(ros_node, 'truss_plant', lockstep_timeout=0.3, safe_force=0.0123)
    command_pub.publish(ForceCommand(step=0, force=0.5))      # answer the request of step 0
    assert spin_until(ros_node, lambda: len(states) >= 16, 15.0), \
        f'{len(states)} states within 15 s: the new lockstep_timeout did not apply'
    assert [s.step for s in states[:16]] == list(range(16))
    assert all(s.force == 0.5 for s in states[1:6])              # the command of step 0
    assert all(s.force == 0.0123 for s in states[6:16])          # timed out: the new safe_force
    assert 'within 0.3 s: going on with safe_force = 0.0123' in plant.log_tail(40), \
        plant.log_tail(40)


def test_realtime_plant_takes_a_new_command_timeout(ros_node, node_processes):
    """Check that a realtime plant takes a new command_timeout at run time.

    command_timeout raised from 0.2 s to 3 s at run time: after the last command the plant
    holds it at least 3 s before it applies safe_force.
    """
    from truss_msgs.msg import ForceCommand, TrussState
    from truss_runtime.contract import COMMAND, LOOP_QOS, STATE
    arrivals = []
    ros_node.create_subscription(TrussState, STATE.name,
                                 lambda m: arrivals.append((time.monotonic(), m.force, m.step)),
                                 LOOP_QOS)
    command_pub = ros_node.create_publisher(ForceCommand, COMMAND.name, LOOP_QOS)
    node_processes('truss_plant', 'plant_node', '--params-file', PAPER_YAML,
                   '-p', 'time_mode:=realtime', '-p', 'expected_subscribers:=1',
                   '-p', 'command_timeout:=0.2', '-p', 'safe_force:=0.0123')
    assert spin_until(ros_node, lambda: arrivals, 15.0), 'no first state within 15 s'

    def command():          # as a controller answers: the step of the newest state seen
        command_pub.publish(ForceCommand(step=arrivals[-1][2], force=0.5))

    def command_and_spin():
        command()
        ros_node.executor_for_test.spin_once(timeout_sec=0.01)
        return len(arrivals) > 20 and all(f == 0.5 for _, f, _ in arrivals[-20:])
    deadline = time.monotonic() + 15.0
    while not command_and_spin():
        assert time.monotonic() < deadline, 'the plant did not apply the commands in 15 s'
    _set(ros_node, 'truss_plant', command_timeout=3.0)
    command()
    last_sent = time.monotonic()
    n = len(arrivals)
    assert spin_until(ros_node, lambda: any(f == 0.0123 for _, f, _ in arrivals[n:]), 15.0), \
        'safe_force never applied within 15 s of the last command'
    first_safe = next(t for t, f, _ in arrivals[n:] if f == 0.0123)
    # the plant received the last command after it was sent and published the first safe
    # state 3 s after that at the earliest; the probe saw it later still
    assert first_safe - last_sent >= 3.0, first_safe - last_sent


def test_realtime_controller_takes_a_new_law_at_run_time(ros_node, node_processes):
    """Check that a realtime controller takes a new control law at run time.

    A realtime controller fed a constant state: after lambda and fuzzy_outputs change, its
    commands are the core's for the new values; then it takes another law with one of that
    law's parameters, a switch to pid starts from a zero integral, and an unknown law is
    refused naming the registered ones.
    """
    from truss_msgs.msg import ControllerStatus, TrussState
    from truss_runtime.contract import LOOP_QOS, STATE, STATUS
    statuses = []
    ros_node.create_subscription(ControllerStatus, STATUS.name, statuses.append, STATUS.qos)
    state_pub = ros_node.create_publisher(TrussState, STATE.name, LOOP_QOS)
    node_processes('fuzzy_fl_controller', 'controller_node', '--params-file', PAPER_YAML,
                   '-p', 'time_mode:=realtime', '-p', 'state_timeout:=5.0')
    core = load_scenario(PAPER_YAML, [])[1]
    x = core.config.x_desired[0] + 0.03
    assert spin_until(ros_node, lambda: state_pub.get_subscription_count() > 0, 15.0)
    step = [0]

    def feed_until(predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while not (statuses and predicate(statuses[-1])):
            assert time.monotonic() < deadline, f'{what} within {timeout} s'
            step[0] += 1
            state_pub.publish(TrussState(step=step[0], x=x, x_dot=0.0))
            ros_node.executor_for_test.spin_once(timeout_sec=0.005)
        return statuses[-1]

    before = feed_until(lambda s: s.fault == '', 15.0, 'no fault-free status')
    assert before.force == pytest.approx(core.compute(x, 0.0).force, rel=1e-12)
    outputs = [0.5 * d for d in core.config.fuzzy_outputs]
    _set(ros_node, 'fuzzy_fl_controller', **{'lambda': 0.8, 'fuzzy_outputs': outputs})
    core.reconfigure(**{'lambda': 0.8, 'fuzzy_outputs': tuple(outputs)})
    expected = core.compute(x, 0.0)
    after = feed_until(lambda s: s.s == pytest.approx(expected.s, rel=1e-12), 10.0,
                       'no status with the new lambda')
    assert after.force == pytest.approx(expected.force, rel=1e-12)
    assert after.disturbance_estimate == pytest.approx(expected.disturbance_estimate, rel=1e-12)
    assert after.force != before.force
    # another law and one of its own parameters (LAW.PARAM), as ros2 param set sets them
    _set(ros_node, 'fuzzy_fl_controller', **{'mode': 'smc', 'smc.switching_gain': 0.2})
    core.reconfigure(**{'mode': 'smc', 'smc.switching_gain': 0.2})
    expected = core.compute(x, 0.0)
    smc = feed_until(lambda s: s.mode == 'smc' and s.force == pytest.approx(expected.force,
                                                                             rel=1e-12),
                     10.0, 'no smc status with the new switching gain')
    assert list(smc.term_names) == ['switching'] and smc.s == pytest.approx(expected.s)
    # a switch starts the new law reset: pid's first integral is 0, then it grows
    first = len(statuses)
    _set(ros_node, 'fuzzy_fl_controller', **{'mode': 'pid', 'pid.ki': 0.5})
    feed_until(lambda s: s.mode == 'pid' and s.terms[0] != 0.0, 10.0, 'no pid integral')
    pid = [s for s in statuses[first:] if s.mode == 'pid']
    assert list(pid[0].term_names) == ['integral'] and pid[0].terms[0] == 0.0
    from lifecycle_client import set_parameters
    from rclpy.parameter import Parameter
    refused = set_parameters(ros_node, 'fuzzy_fl_controller', [Parameter('mode', value='nope')])
    assert not refused[0].successful and "'pid'" in refused[0].reason, refused[0].reason


def test_driver_refuses_lockstep_with_a_hardware_adapter():
    """Check that a driver refuses lockstep with a hardware adapter, naming the adapter.

    A driver whose adapter is hardware (simulated = False) stops at start-up in lockstep,
    naming the adapter; the same driver starts in realtime.
    """
    import rclpy

    from truss_plant.hardware.adapter import ADAPTER_PARAMS, Measurement, TrussAdapter
    from truss_plant.plant_node import TrussPlantNode
    from truss_plant.stepping import RealtimeStepping
    from truss_runtime.spin import StartupError

    class BenchRig(TrussAdapter):
        """A hardware adapter of the kind step 1 of the driver template asks for: a rig at rest.

        Its sensors read a still truss, its actuator holds the force written.
        """

        step_size = 0.001
        force = 0.0

        def read(self) -> Measurement:
            return Measurement(0.3, 0.0, self.force)

        def write(self, force: float) -> None:
            self.force = force

    for mode, refused in (('lockstep', True), ('realtime', False)):
        rclpy.init(args=['--ros-args', '--params-file', PAPER_YAML, '-p', f'time_mode:={mode}'])
        node = None
        try:
            if refused:
                with pytest.raises(StartupError, match='time_mode lockstep needs a simulated '
                                   'adapter; BenchRig is hardware: use realtime'):
                    TrussPlantNode(lambda params: BenchRig(), ADAPTER_PARAMS)
            else:
                node = TrussPlantNode(lambda params: BenchRig(), ADAPTER_PARAMS)
                assert isinstance(node.stepping, RealtimeStepping) and node.active
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()


def test_realtime_catch_up_does_not_adapt_twice_on_one_state(tmp_path):
    """Check that a realtime catch-up does not adapt twice on one state.

    Adaptive mode in realtime: every control sample on the same state (the loop's own
    ticks and a late tick's catch-up of 5) publishes a command, but the rule outputs adapt
    once for that state, exactly as the core does for one control step.
    """
    import rclpy

    from fuzzy_fl_controller.controller_node import FuzzyFLControllerNode
    from fuzzy_fl_controller.core.controller import Controller
    from truss_msgs.msg import TrussState
    params = tmp_path / 'adaptive.yaml'             # after paper.yaml: its values win
    params.write_text('fuzzy_fl_controller:\n  ros__parameters:\n    mode: adaptive\n'
                      '    state_timeout: 30.0\n    thread_priority: 0\n')
    rclpy.init(args=['--ros-args', '--params-file', PAPER_YAML, '-p', 'time_mode:=realtime',
                     '--params-file', str(params)])
    node = None
    try:
        node = FuzzyFLControllerNode()
        assert node.controller.config.mode == 'adaptive'
        core = Controller(node.controller.config)
        x = core.config.x_desired[0] + 0.001    # a small s: one step stays below D_hat_max
        node.timing.on_state(TrussState(step=5, tau=0.03, x=x, x_dot=0.0))
        wait_for(lambda: node.counters['commands'] >= 10, 30.0,
                 'ten control samples of the realtime loop on the one state')
        node.timing._on_period(5)                   # a late tick: five samples due at once
        core.compute(x, 0.0)                      # one control step of the core
        assert node.counters['commands'] >= 15
        assert node.controller.law.outputs == core.law.outputs
        adapted = [abs(d) for d in core.law.outputs]
        assert 0.0 < max(adapted) < 0.2 * core.config.output_bound, adapted
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
