"""The fault path: an adapter that fails mid-run never holds a stale force silently."""

import os
import sys
import time

from lifecycle_client import change_state, get_state
import pytest

from conftest import PAPER_YAML, ROOT, spin_until

FAILING_DRIVER = os.path.join(ROOT, 'tests', 'failing_driver.py')
FAILING_CONTROLLER = os.path.join(ROOT, 'tests', 'failing_controller.py')
DIAGNOSTICS_PERIOD = 1.0          # s, CounterDiagnostics
FAIL_AFTER = 300


def _start(tmp_path, name, command):
    """Start ``command`` as the node ``name``, its log and status file in ``tmp_path``."""
    from truss_runtime.processes import NodeProcess, status_path_for
    log = str(tmp_path / f'{name}.log')
    proc = NodeProcess.from_command(name, command, log, status_path_for(log))
    proc.start()
    return proc


def _start_failing_driver(tmp_path, fail_in, *ros_args, fail_after=FAIL_AFTER):
    return _start(tmp_path, 'truss_plant', [
        sys.executable, FAILING_DRIVER, '--fail-after', str(fail_after), '--fail-in', fail_in,
        '--io-log', str(tmp_path / 'io.log'), '--ros-args', *ros_args])


def _start_failing_controller(tmp_path, fail_after, *ros_args):
    return _start(tmp_path, 'fuzzy_fl_controller', [
        sys.executable, FAILING_CONTROLLER, '--fail-after', str(fail_after),
        '--io-log', str(tmp_path / 'law.log'), '--ros-args', *ros_args])


def _plant_diagnostics(ros_node, node_name='/truss_plant'):
    """Collect the plant's /diagnostics statuses with the time each was published.

    Returns a list, filled while ``ros_node`` spins, of (publication wall time: the header
    stamp, DiagnosticStatus) of every /diagnostics status of the plant (or of ``node_name``;
    stamped from its clock, wall time here). The stamp, not the arrival: the probe's Python
    executor may be seconds behind a lockstep flood of states.
    """
    from diagnostic_msgs.msg import DiagnosticArray

    from truss_runtime.contract import stamp_to_ns
    received = []

    def on_msg(msg):
        sent = stamp_to_ns(msg.header.stamp) * 1e-9
        received.extend((sent, s) for s in msg.status if s.name == node_name)
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', on_msg, 10)
    return received


def _errors(received):
    from diagnostic_msgs.msg import DiagnosticStatus
    return [(t, s) for t, s in received if s.level == DiagnosticStatus.ERROR]


def _fault_reported(ros_node, diagnostics, node: str, process) -> tuple:
    """Wait for the first ERROR from ``node`` and for ``node`` to end unconfigured.

    ``diagnostics`` holds ``node``'s /diagnostics statuses; the ERROR goes out first, then
    on_error runs. Returns (its time, status) of the ERROR.
    """
    assert spin_until(ros_node, lambda: _errors(diagnostics), 60.0), \
        f'no ERROR on /diagnostics from {node}\n{process.log_tail()}'
    t_error, status = _errors(diagnostics)[0]
    assert spin_until(ros_node, lambda: get_state(ros_node, node) == 'unconfigured', 10.0), \
        f'{node} did not end unconfigured'
    return t_error, status


@pytest.mark.parametrize('mode, fail_in', [('realtime', 'read'), ('realtime', 'write'),
                                           ('lockstep', 'read')])
def test_failing_adapter_takes_the_fault_path(ros_node, node_processes, tmp_path, mode,
                                              fail_in):
    """Check that driver_node takes the fault path when its adapter fails.

    driver_node (controller running) whose adapter raises OSError after 300 calls:
    safe_force written where the actuator still takes it, /diagnostics ERROR with the
    reason within one diagnostics period, no more states, the node unconfigured (on_error,
    adapter closed), the counters and the reason in its status file, exit code 1.
    """
    from truss_msgs.msg import TrussState
    from truss_runtime.contract import LOOP_QOS, STATE
    states = []
    ros_node.create_subscription(TrussState, STATE.name, states.append, LOOP_QOS)
    diagnostics = _plant_diagnostics(ros_node)
    args = ('--params-file', PAPER_YAML, '-p', f'time_mode:={mode}')
    node_processes('fuzzy_fl_controller', 'controller_node', *args)
    driver = _start_failing_driver(tmp_path, fail_in, *args, '-p', 'autostart:=false')
    try:
        # the probe hears the plant's /diagnostics before the run (and its failure) starts
        assert spin_until(ros_node, lambda: diagnostics, 30.0), 'no /diagnostics from the plant'
        assert change_state(ros_node, 'truss_plant', 'configure')
        assert change_state(ros_node, 'truss_plant', 'activate')
        t_error, status = _fault_reported(ros_node, diagnostics, 'truss_plant', driver)
        io = (tmp_path / 'io.log').read_text().split('\n')
        fail_line = next(i for i, line in enumerate(io) if line.startswith('fail '))
        latency = t_error - float(io[fail_line].split()[1])
        print(f'{mode}/{fail_in}: adapter failure to /diagnostics ERROR {latency * 1e3:.1f} ms')
        assert latency < DIAGNOSTICS_PERIOD, f'ERROR {latency:.3f} s after the failure'
        assert 'OSError' in status.message and 'sensor bus' in status.message, status.message
        values = {kv.key: kv.value for kv in status.values}
        # live values, as at the fault: the lifecycle state and the publisher's drop count
        assert values['lifecycle_state'] == 'active' and values['states_dropped'] == '0', \
            values
        assert int(values['published']) >= FAIL_AFTER - 1, values

        before = [float(line.split()[1]) for line in io[:fail_line] if line.startswith('write')]
        after = io[fail_line + 1:]
        assert any(f != 0.0 for f in before), 'the controller never commanded a force'
        assert 'close' in after, 'the adapter was not closed'
        written_after = [float(line.split()[1]) for line in after if line.startswith('write')]
        if fail_in == 'read':
            assert written_after and all(f == 0.0 for f in written_after), written_after
        else:
            assert written_after == []
            assert 'safe_force could not be written' in driver.log_tail(200)

        n_states = len(states)
        assert spin_until(ros_node, lambda: len(_errors(diagnostics)) >= 2,
                          3 * DIAGNOSTICS_PERIOD), 'the ERROR was not repeated'
        assert len(states) == n_states, 'states after the fault'
        status = driver.status()
        assert 'OSError' in status['fault'] and 'sensor bus' in status['fault'], status
        assert status['counters']['published'] >= FAIL_AFTER - 1, status
    finally:
        code = driver.stop()
    assert code == 1, f'exit {code} after an unrecovered fault\n{driver.log_tail()}'


def test_faulted_run_ends_with_its_reason(ros_node, node_processes, tmp_path):
    """Report a fault that ended a run: the node and the reason, from its status file.

    With shutdown_when_done (as run_experiment runs the plant) a fault ends the process
    with code 1.
    """
    from truss_bringup.experiment import exit_report
    from truss_runtime.status import read_status
    args = ('--params-file', PAPER_YAML, '-p', 'time_mode:=realtime')
    status_file = tmp_path / 'truss_plant.status.json'
    node_processes('fuzzy_fl_controller', 'controller_node', *args)
    driver = _start_failing_driver(tmp_path, 'read', *args, '-p', 'periods:=10.0',
                                   '-p', 'shutdown_when_done:=true',
                                   '-p', f'status_file:={status_file}')
    try:
        deadline = time.monotonic() + 60.0
        while driver.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert driver.poll() == 1, f'exit {driver.poll()}\n{driver.log_tail()}'
    finally:
        driver.stop()
    report = exit_report(driver.name, driver.poll(), read_status(str(status_file)))
    assert report.startswith('truss_plant exited with code 1: ') and 'OSError' in report, report


def test_adapter_that_cannot_open_fails_configure_safely(ros_node, tmp_path):
    """Check that an adapter whose open() raises fails configure safely.

    Configure goes through on_error (the adapter closed) back to unconfigured with a
    /diagnostics ERROR naming it; with autostart the process exits with code 2 and the
    reason.
    """
    diagnostics = _plant_diagnostics(ros_node)
    args = ('--params-file', PAPER_YAML, '-p', 'time_mode:=realtime')
    driver = _start_failing_driver(tmp_path, 'open', *args, '-p', 'autostart:=false',
                                   fail_after=0)
    try:
        assert get_state(ros_node, 'truss_plant', timeout=30.0) == 'unconfigured'
        assert not change_state(ros_node, 'truss_plant', 'configure')
        assert get_state(ros_node, 'truss_plant') == 'unconfigured'
        assert spin_until(ros_node, lambda: _errors(diagnostics), 5.0), 'no ERROR'
        message = _errors(diagnostics)[0][1].message
        assert message.startswith('configure: OSError') and 'open' in message, message
        assert (tmp_path / 'io.log').read_text().split()[-1] == 'close'
    finally:
        code = driver.stop()
    assert code == 1, driver.log_tail()
    (tmp_path / 'autostart').mkdir()
    driver = _start_failing_driver(tmp_path / 'autostart', 'open', *args, fail_after=0)
    deadline = time.monotonic() + 30.0
    while driver.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert driver.poll() == 2, driver.log_tail()
    assert driver.status()['fault'].startswith('configure: OSError'), driver.status()
    assert 'cannot start: configure: OSError' in driver.log_tail(), driver.log_tail()


CONTROL_FAIL_AFTER = 60           # control steps: about 2 s of realtime at seconds_per_tau 1
PLANT_SAFE_FORCE = 0.001          # the plant's safe_force, told apart from the safe command 0


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_failing_control_law_takes_the_controller_fault_path(ros_node, node_processes,
                                                             tmp_path, mode):
    """Check that controller_node takes its fault path when its control law fails.

    controller_node (autostart) whose control law raises ZeroDivisionError at its 61st
    control step, against the real plant_node: /diagnostics ERROR with the reason within one
    diagnostics period, the controller unconfigured (on_error), one safe command (force 0,
    fault controller_fault) and then no command at all, so the plant's own watchdog applies
    its safe_force (lockstep: timeouts, realtime: command_lapses); the reason and the
    counters in its status file, exit code 1.
    """
    from truss_msgs.msg import ControllerStatus, ForceCommand, TrussState
    from truss_runtime.contract import COMMAND, LATEST_QOS, LOOP_QOS, STATE, STATUS
    states, commands, statuses = [], [], []
    # the newest state only: a probe that keeps all would hold the lockstep loop back
    ros_node.create_subscription(TrussState, STATE.name, states.append, LATEST_QOS)
    ros_node.create_subscription(ForceCommand, COMMAND.name, commands.append, LOOP_QOS)
    ros_node.create_subscription(ControllerStatus, STATUS.name, statuses.append, STATUS.qos)
    diagnostics = _plant_diagnostics(ros_node, '/fuzzy_fl_controller')
    plant_diagnostics = _plant_diagnostics(ros_node)
    args = ('--params-file', PAPER_YAML, '-p', f'time_mode:={mode}')
    controller = _start_failing_controller(tmp_path, CONTROL_FAIL_AFTER, *args)
    # the probe hears the controller's /diagnostics before a plant (and the failure) exists
    assert spin_until(ros_node, lambda: diagnostics, 30.0), \
        f'no /diagnostics from the controller\n{controller.log_tail()}'
    node_processes('truss_plant', 'plant_node', *args, '-p', f'safe_force:={PLANT_SAFE_FORCE}')
    watchdog = 'timeouts' if mode == 'lockstep' else 'command_lapses'

    def plant_counter(key):
        return max((int({kv.key: kv.value for kv in s.values}.get(key, 0))
                    for _, s in plant_diagnostics), default=0)
    try:
        t_error, status = _fault_reported(ros_node, diagnostics, 'fuzzy_fl_controller',
                                          controller)
        law = (tmp_path / 'law.log').read_text().split('\n')
        assert sum(line.startswith('compute ') for line in law) == CONTROL_FAIL_AFTER
        fail_time = float(next(line for line in law if line.startswith('fail ')).split()[1])
        latency = t_error - fail_time
        print(f'{mode}: control law failure to /diagnostics ERROR {latency * 1e3:.1f} ms')
        assert latency < DIAGNOSTICS_PERIOD, f'ERROR {latency:.3f} s after the failure'
        assert 'ZeroDivisionError' in status.message and 'control law' in status.message, \
            status.message
        where = '_on_state' if mode == 'lockstep' else 'control thread died'
        assert status.message.startswith(where), status.message

        # the plant's watchdog takes over: its safe_force in the states, its counter counts
        assert spin_until(ros_node, lambda: plant_counter(watchdog) >= 1 and states
                          and states[-1].force == PLANT_SAFE_FORCE, 10.0), \
            (f'the plant did not apply its safe_force: {watchdog} {plant_counter(watchdog)}, '
             f'last force {states[-1].force if states else None}')
        n_commands, n_states = len(commands), len(states)
        more = 10 if mode == 'lockstep' else 100     # 2 lockstep timeouts, 0.6 s of realtime
        assert spin_until(ros_node, lambda: len(states) >= n_states + more, 10.0), \
            'the plant stopped publishing'
        assert len(commands) == n_commands, 'commands after the fault'
        assert all(s.force == PLANT_SAFE_FORCE for s in states[n_states:])

        answered = {s.step for s in statuses if s.fault == ''}
        assert 0 < len(answered) <= CONTROL_FAIL_AFTER, len(answered)
        faulted = [s for s in statuses if s.fault]
        assert [(s.fault, s.force) for s in faulted] == [('controller_fault', 0.0)], faulted
        assert statuses[-1] is faulted[0], 'a status after the safe command'
        assert commands[-1].force == 0.0 and commands[-1].step == faulted[0].step
        status = controller.status()
        assert 'ZeroDivisionError' in status['fault'], status
        assert status['counters']['commands'] > 0, status
        assert 'Traceback' in controller.log_tail(200)       # for people: where it failed
    finally:
        code = controller.stop()
    assert code == 1, f'exit {code} after an unrecovered fault\n{controller.log_tail()}'
