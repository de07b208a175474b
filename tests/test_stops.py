"""Every stop is clean, in every state: the stop matrix.

SIGINT and SIGTERM end each process with exit code 0, no traceback, its final status record
(``final``, the counters, a managed node ``finalized``) and the actuator safe:

* the managed nodes (``plant_node`` in lockstep, ``driver_node`` on the simulated adapter in
  both time modes and on UDP in realtime, ``controller_node`` in realtime) in each of
  unconfigured, inactive and active: the plant side leaves ``safe_force`` as the last force
  it wrote (``output_force``; here 0.05, told apart from the zero of ``close()``), a UDP
  driver's device takes a zero-force packet as its last command (its ``command_force``);
  an active controller's last command is its safe command (zero force, fault
  ``controller_stopped``), which is not counted as a fault;
* a stop that arrives during a transition (a configure, held by tests/slow_stop.py) lets
  it end, then stops as cleanly;
* the plain processes, while running: ``recorder_node`` (its file finished),
  ``live_bridge``, ``truss_device``;
* a second SIGINT or SIGTERM while a process stops (its shutdown held by
  tests/slow_stop.py) ends it at once: exit code 128 + the signal (130, 143), one line
  saying so, no traceback, and no final record (the rest was skipped).

Each case is a process of its own; tests/stop_matrix.py starts them all at once and brings
each to its state, and each test signals and checks its own.
"""

import os
import signal

import pytest
from stop_matrix import (
    MANAGED,
    PLAIN,
    SAFE_FORCE,
    SECOND,
    SIGNALS,
    STATES,
    Matrix,
    wait_exit,
)

from conftest import spin_until, wait_for

STOP_WAIT = 15.0           # s a stopping process is given: far above a clean stop
COUNTERS = {'plant': {'published', 'commands_applied', 'timeouts', 'command_lapses'},
            'controller': {'commands', 'safe_commands', 'state_lapses', 'late_cycles'},
            'recorder_node': set(), 'live_bridge': {'relayed', 'clients_subscribed'},
            'truss_device': {'steps', 'sent', 'commands', 'command_lapses'}}
MCAP_MAGIC = b'\x89MCAP0\r\n'


@pytest.fixture(scope='module')
def matrix(tmp_path_factory, module_ros_node):
    """Every process of the matrix, each in its state (tests/stop_matrix.py)."""
    cases = Matrix(tmp_path_factory.mktemp('stops'))
    try:
        cases.start()
        cases.bring_to_states(module_ros_node)
        yield cases
    finally:
        cases.stop()


def _engage(peer, what: str) -> None:
    """Spin the peer until it takes part in the loop (30 s at most)."""
    wait_for(lambda: (peer.spin(), peer.engaged())[1], 30.0,
             f'{what}: the probe took part in the loop', interval=0.0)


def _zero_force_outage(device, lapses: int) -> None:
    """Wait for an outage of the device's commands after ``lapses`` whose last command is 0.

    That is: the last actuator packet the device took before the driver went silent
    commanded zero force, and the device held it (a stall of the driver before its stop may
    have made an outage of its own, with the force it commanded then).
    """
    def outage():
        status = device.status()
        return (status.get('command_stale') and status.get('command_force') == 0.0
                and status['counters']['command_lapses'] > lapses)
    wait_for(outage, 5.0, f'{device.proc.name}: commands ending with a zero force')


def _stopped(case, code: int) -> dict:
    """Check the exit code and the output of a stopped process; its final status."""
    log = case.log()
    assert code == 0, f'{case.name}: exit code {code}:\n{log}'
    assert 'Traceback' not in log, f'{case.name}:\n{log}'
    status = case.status()
    assert status.get('final') is True, f'{case.name}: no final record: {status}'
    return status


@pytest.mark.parametrize('sig', SIGNALS)
@pytest.mark.parametrize('kind', MANAGED)
@pytest.mark.parametrize('state', STATES)       # the outer loop: the busy active ones first
def test_a_managed_node_stops_cleanly_in_each_state(matrix, module_ros_node, kind, state,
                                                    sig):
    case = matrix.managed[kind, state, sig]
    assert case.status().get('lifecycle_state') == state, case.status()
    controller = kind == 'controller_node'
    peer = case.peer                      # active: a peer, so that the output is not safe
    if peer is not None:
        _engage(peer, case.name)
    lapses = case.device.counter('command_lapses') if case.device else 0
    case.proc.process.send_signal(getattr(signal, sig))
    code = wait_exit(case.proc, STOP_WAIT, peer.spin if peer else None)
    status = _stopped(case, code)
    assert status['exit_code'] == 0 and status['fault'] is None, status
    assert status['lifecycle_state'] == 'finalized', status
    counters = status['counters']
    assert COUNTERS['controller' if controller else 'plant'] <= set(counters), counters
    if controller and peer is not None:
        assert spin_until(module_ros_node, lambda: peer.statuses[-1].fault != '', 5.0)
        stop_commands = [s for s in peer.statuses if s.fault == 'controller_stopped']
        assert len(stop_commands) == 1 and peer.statuses[-1] is stop_commands[0], \
            [s.fault for s in peer.statuses[-5:]]
        assert stop_commands[0].force == 0.0 and peer.commands[-1].force == 0.0
        assert counters['safe_commands'] == sum(s.fault not in ('', 'controller_stopped')
                                                for s in peer.statuses), counters
    if not controller:
        expected = None if state == 'unconfigured' else SAFE_FORCE
        assert status.get('output_force') == expected, status
        if peer is not None:
            assert counters['commands_applied'] > 0, counters
    if case.device is not None:           # the device applies the zero of close()
        _zero_force_outage(case.device, lapses)
        assert case.device.proc.stop() == 0, case.device.log()   # it outlived its driver


@pytest.mark.parametrize('sig', SIGNALS)
def test_a_stop_during_a_transition_lets_it_end_then_is_clean(matrix, sig):
    case = matrix.transition[sig]
    assert case.status().get('lifecycle_state') == 'unconfigured'     # configuring now
    case.proc.process.send_signal(getattr(signal, sig))
    open(case.release, 'w').close()                                   # the configure ends
    status = _stopped(case, wait_exit(case.proc, STOP_WAIT))
    assert status['lifecycle_state'] == 'finalized' and status['exit_code'] == 0, status
    assert status['output_force'] == SAFE_FORCE, status      # configured, then made safe


@pytest.mark.parametrize('sig', SIGNALS)
@pytest.mark.parametrize('kind', PLAIN)
def test_a_plain_process_stops_cleanly_while_running(matrix, kind, sig):
    case = matrix.plain[kind, sig]
    case.proc.process.send_signal(getattr(signal, sig))
    status = _stopped(case, wait_exit(case.proc, STOP_WAIT))
    assert COUNTERS[kind] <= set(status['counters']), status
    if kind == 'recorder_node':
        assert status['drain']['complete'], status
        with open(case.output, 'rb') as f:
            f.seek(-len(MCAP_MAGIC), os.SEEK_END)
            assert f.read() == MCAP_MAGIC, f'{case.output}: not finished'
    if kind == 'truss_device':
        assert status['counters']['steps'] > 0 and 'command_force' in status, status


@pytest.mark.parametrize('kind,first,second', SECOND)
def test_a_second_signal_while_stopping_ends_the_process_at_once(matrix, kind, first,
                                                                 second):
    case = matrix.second[kind, first, second]
    case.proc.process.send_signal(getattr(signal, first))
    wait_for(lambda: os.path.exists(case.mark) or case.proc.poll() is not None, STOP_WAIT,
             f'{case.name}: its shutdown began')
    assert case.proc.poll() is None, f'{case.name} ended on the first signal'
    case.proc.process.send_signal(getattr(signal, second))
    code = wait_exit(case.proc, STOP_WAIT)         # its shutdown would take 60 s more
    log = case.log()
    expected = 128 + getattr(signal, second)
    assert code == expected, f'{case.name}: exit code {code}:\n{log}'
    assert f'{second} again while stopping: exiting at once with code {expected}' in log, log
    assert 'Traceback' not in log, log
    assert not case.status().get('final'), case.status()     # the rest was skipped
