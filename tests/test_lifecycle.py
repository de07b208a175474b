"""Managed (lifecycle) nodes: transitions, autostart, parameters refused while configured."""

import time

from lifecycle_client import available_transitions, change_state, get_state, set_parameters

from conftest import PAPER_YAML, spin_until

REALTIME = ('--params-file', PAPER_YAML, '-p', 'time_mode:=realtime')
PLANT, CONTROLLER = 'truss_plant', 'fuzzy_fl_controller'


def _recorded(ros_node):
    from truss_msgs.msg import ForceCommand, TrussState
    from truss_runtime.contract import COMMAND, LOOP_QOS, STATE
    seen = {'states': [], 'commands': []}
    ros_node.create_subscription(TrussState, STATE.name, seen['states'].append, LOOP_QOS)
    ros_node.create_subscription(ForceCommand, COMMAND.name, seen['commands'].append,
                                 LOOP_QOS)
    return seen


def _last_forces(states, n, predicate):
    return len(states) >= n and all(predicate(s.force) for s in states[-n:])


def test_lifecycle_transitions_of_plant_and_controller(ros_node, node_processes):
    """Walk the plant and the controller through every lifecycle transition.

    autostart false: both wait unconfigured; configure, activate, deactivate (the
    controller stops commanding, the plant applies safe_force; the plant stops stepping and
    goes on from the same step), cleanup, shutdown; a parameter that needs reconfiguration is
    refused while configured and accepted while unconfigured.
    """
    from rclpy.parameter import Parameter
    seen = _recorded(ros_node)
    states, commands = seen['states'], seen['commands']
    processes = {
        CONTROLLER: node_processes('fuzzy_fl_controller', 'controller_node', *REALTIME,
                                   '-p', 'autostart:=false'),
        PLANT: node_processes('truss_plant', 'plant_node', *REALTIME, '-p', 'autostart:=false',
                              '-p', 'expected_subscribers:=2', '-p', 'command_timeout:=0.1')}
    for name in (PLANT, CONTROLLER):
        assert get_state(ros_node, name, timeout=30.0) == 'unconfigured'
        assert set(available_transitions(ros_node, name)) == {'configure', 'shutdown'}
    assert ros_node.count_publishers('/truss/state') == 0       # nothing built yet
    ok = set_parameters(ros_node, PLANT, [Parameter('periods', value=0.0)])
    assert ok[0].successful, ok[0].reason                        # unconfigured: accepted

    for name in (CONTROLLER, PLANT):
        assert change_state(ros_node, name, 'configure')
        assert get_state(ros_node, name) == 'inactive'
    assert spin_until(ros_node, lambda: ros_node.count_publishers('/truss/state') == 1, 10.0)
    refused = set_parameters(ros_node, PLANT, [Parameter('time_mode', value='lockstep')])
    assert not refused[0].successful
    assert 'needs a reconfiguration' in refused[0].reason and 'inactive' in refused[0].reason
    assert states == [] and commands == []                       # inactive: nothing sent

    for name in (CONTROLLER, PLANT):
        assert change_state(ros_node, name, 'activate')
        assert get_state(ros_node, name) == 'active'
    assert spin_until(ros_node, lambda: _last_forces(states, 10, lambda f: f != 0.0), 30.0), \
        'the controller did not take over'
    refused = set_parameters(ros_node, CONTROLLER, [Parameter('alpha2_hat', value=90.0)])
    assert not refused[0].successful and 'active' in refused[0].reason

    # controller inactive: no commands; the plant's watchdog applies safe_force (0)
    assert change_state(ros_node, CONTROLLER, 'deactivate')
    assert get_state(ros_node, CONTROLLER) == 'inactive'
    assert spin_until(ros_node, lambda: _last_forces(states, 20, lambda f: f == 0.0), 10.0), \
        'the plant did not apply safe_force after the controller was deactivated'
    n_commands = len(commands)
    n_states = len(states)
    assert spin_until(ros_node, lambda: len(states) >= n_states + 20, 10.0)
    assert len(commands) == n_commands, 'an inactive controller published commands'
    assert change_state(ros_node, CONTROLLER, 'activate')
    assert spin_until(ros_node, lambda: _last_forces(states, 10, lambda f: f != 0.0), 10.0)

    # plant inactive: stepping stops, the adapter (its state) is kept
    assert change_state(ros_node, PLANT, 'deactivate')
    assert get_state(ros_node, PLANT) == 'inactive'
    stopped_at = states[-1].step
    assert change_state(ros_node, PLANT, 'activate')
    assert spin_until(ros_node, lambda: states[-1].step > stopped_at + 10, 10.0)
    resumed = [s.step for s in states if s.step > stopped_at]
    assert resumed[0] == stopped_at + 1, 'the plant did not go on from the same step'

    for name in (PLANT, CONTROLLER):
        assert change_state(ros_node, name, 'deactivate')
        assert change_state(ros_node, name, 'cleanup')
        assert get_state(ros_node, name) == 'unconfigured'
    assert spin_until(ros_node, lambda: ros_node.count_publishers('/truss/state') == 0, 10.0)
    for name in (PLANT, CONTROLLER):          # finalized: the process ends, exit code 0
        assert change_state(ros_node, name, 'shutdown')
        proc = processes[name]
        deadline = time.monotonic() + 10.0
        while proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() == 0, f'{name}: exit {proc.poll()} after shutdown'


def test_autostart_is_the_default(ros_node, node_processes):
    seen = _recorded(ros_node)
    node_processes('truss_plant', 'plant_node', *REALTIME, '-p', 'expected_subscribers:=0')
    assert spin_until(ros_node, lambda: len(seen['states']) > 10, 30.0), 'no states'
    assert get_state(ros_node, PLANT) == 'active'


def test_invalid_change_refused_while_unconfigured(ros_node, node_processes):
    """Check that an invalid change is refused, with its reason, while unconfigured.

    Unconfigured, a change is validated with the others (reason returned); configure then
    builds the node from the valid values.
    """
    from rclpy.parameter import Parameter
    node_processes('truss_plant', 'plant_node', *REALTIME, '-p', 'autostart:=false')
    assert get_state(ros_node, PLANT, timeout=30.0) == 'unconfigured'
    # each value alone is valid, together they are not (decimation not an integer)
    ok = set_parameters(ros_node, PLANT, [Parameter('plant_rate_factor', value=999.0)])
    assert not ok[0].successful and 'plant_rate_factor' in ok[0].reason
    assert change_state(ros_node, PLANT, 'configure')
    assert get_state(ros_node, PLANT) == 'inactive'
