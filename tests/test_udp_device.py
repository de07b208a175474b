"""driver_node over a real transport: UdpTruss to the truss_device emulator, in realtime.

UDP on loopback, ephemeral ports; faults of the device and of the link, the driver's fault
path when its device dies (/diagnostics ERROR, on_error, configure again).
run_experiment's report of such a run is in test_udp_runs.py, a flood of the link and a
stranger at the actuator in test_udp_flood.py.
"""

import itertools
import math
import signal
import socket
import subprocess
import time

import numpy as np
import pytest
from test_check_plant import SECONDS_PER_TAU_100HZ, check_plant, verdicts
from udp_device import kill9, lifecycle_state

from conftest import PAPER_YAML, report_failed_attempt, spin_until

SECONDS_PER_TAU_1KHZ = 1e-3 / (math.pi / 500.0)     # plant 1 kHz, control 200 Hz
X_DESIRED = 0.68


# the drivers' device_read_timeout in the 1 kHz loop: ERROR well within 100 ms of a kill, and
# above the default 0.05 s, which a Python device sharing two cores with the nodes can stay
# silent for
READ_TIMEOUT = 0.07


@pytest.fixture
def udp_loop(truss_device, node_processes):
    """Start the realtime loop at 1 kHz over UDP.

    ``start(*driver_args, device_name=...)`` starts a truss_device, the controller_node and
    a driver_node (adapter udp, expected_subscribers 2: the controller and the test's probe;
    device_read_timeout READ_TIMEOUT) connected to it, and returns (device, driver). The
    device fixture is set up first, so it ends last: the driver stops before its device.
    """
    def start(*driver_args, device_name='truss_device'):
        device = truss_device(device_name, SECONDS_PER_TAU_1KHZ)
        node_processes('fuzzy_fl_controller', 'controller_node',
                       *_realtime(SECONDS_PER_TAU_1KHZ))
        driver = _start_driver(node_processes, device, SECONDS_PER_TAU_1KHZ,
                               '-p', 'expected_subscribers:=2',
                               '-p', f'device_read_timeout:={READ_TIMEOUT}', *driver_args)
        return device, driver
    return start


def _realtime(seconds_per_tau):
    return ('--params-file', PAPER_YAML, '-p', 'time_mode:=realtime',
            '-p', f'seconds_per_tau:={seconds_per_tau!r}')


def _start_driver(node_processes, device, seconds_per_tau, *extra, name='driver_node'):
    return node_processes('truss_plant', 'driver_node', *_realtime(seconds_per_tau),
                          '-p', 'adapter:=udp', '-p', f'device_address:={device.address}',
                          *extra, name=name)


class Probe:
    """States (with their arrival time) and controller statuses seen by the test node."""

    def __init__(self, ros_node):
        from truss_msgs.msg import ControllerStatus, TrussState
        from truss_runtime.contract import LOOP_QOS, STATE, STATUS
        self.node = ros_node
        self.states, self.arrivals, self.statuses = [], [], []
        self.watched = []      # processes whose status and log a failed wait reports
        ros_node.create_subscription(TrussState, STATE.name, self._on_state, LOOP_QOS)
        ros_node.create_subscription(ControllerStatus, STATUS.name, self.statuses.append,
                                     STATUS.qos)

    def _on_state(self, msg):
        self.states.append(msg)
        self.arrivals.append(time.monotonic())

    def spin_until(self, predicate, timeout, what):
        """Spin until ``predicate()``; fail naming ``what``, the states seen and the watched."""
        assert spin_until(self.node, predicate, timeout), self.report(what)

    def report(self, what):
        """Return ``what`` with the states seen and each watched process's status and log."""
        last = f', the last at tau {self.states[-1].tau:.4g}' if self.states else ''
        lines = [f'{what}: {len(self.states)} states{last}, '
                 f'{len(self.statuses)} controller statuses']
        for proc in self.watched:
            lines += [f'--- {proc.name}: exit code {proc.poll()}, status {proc.status()}',
                      proc.log_tail()]
        return '\n'.join(lines)

    def tau_after(self, since_index, tau):
        """Return True once a state at index >= since_index has tau >= ``tau``."""
        return len(self.states) > since_index and self.states[-1].tau >= tau

    def converged(self, since_index, tolerance=0.01):
        """Assert that max |x - x_d| over the last forcing period since ``since_index`` is small.

        Small means below ``tolerance``; every state since then is finite too.
        """
        states = self.states[since_index:]
        last = [s.x for s in states if s.tau > states[-1].tau - 4 * math.pi]
        error = max(abs(x - X_DESIRED) for x in last)
        assert error < tolerance, f'max |x - x_d| = {error:.4g} over the last period'
        assert all(math.isfinite(s.x) and math.isfinite(s.x_dot) for s in states)


def _assert_increasing(states):
    """Assert that steps increase strictly (a realtime publisher may drop one, never repeat)."""
    steps = np.array([s.step for s in states])
    assert np.all(np.diff(steps) > 0), 'steps repeated or went back'


@pytest.mark.parametrize('params, message', [
    (['-p', 'device_connect_timeout:=0.3'],
     'cannot start: configure: AdapterError: no sample from the device at 127.0.0.1:{port} '
     'within 0.3 s (is truss_device running there?)'),
    (['-p', 'device_address:=localhost-9870'],
     "parameter 'device_address' = 'localhost-9870' is invalid: a string, 'host:port'"),
    (['-p', 'device_restart:=retry'], "parameter 'device_restart' = 'retry' is invalid: "
     "one of 'fault', 'resync'"),
])
def test_a_udp_driver_that_cannot_start_exits_2_naming_why(params, message):
    from truss_runtime.processes import find_executable
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)    # a port nobody answers on
    silent.bind(('127.0.0.1', 0))
    port = silent.getsockname()[1]
    result = subprocess.run([find_executable('truss_plant', 'driver_node'), '--ros-args',
                             *_realtime(1.0), '-p', 'adapter:=udp',
                             '-p', f'device_address:=127.0.0.1:{port}', *params],
                            capture_output=True, text=True, timeout=30)
    silent.close()
    assert result.returncode == 2, result.stderr
    assert message.format(port=port) in result.stderr + result.stdout
    assert 'Traceback' not in result.stderr


def test_check_plant_passes_against_driver_node_and_truss_device(truss_device, node_processes,
                                                                 tmp_path):
    device = truss_device('truss_device', SECONDS_PER_TAU_100HZ)
    driver = _start_driver(node_processes, device, SECONDS_PER_TAU_100HZ,
                           '-p', 'expected_subscribers:=1')
    args = ('--set', "/**.time_mode='realtime'",
            '--set', f'/**.seconds_per_tau={SECONDS_PER_TAU_100HZ!r}',
            '--max-jitter-us', '15000')
    code, report, out = check_plant(tmp_path, *args)
    if [name for name, ok in verdicts(report).items() if not ok] == ['jitter']:
        code, report, out = check_plant(tmp_path, *args)    # one more window (load)
    assert code == 0 and all(verdicts(report).values()), out
    assert report['mode'] == 'realtime'
    assert device.driver().startswith('127.0.0.1:')
    assert driver.stop() == 0               # the driver first: a device gone is its fault
    assert device.proc.stop() == 0
    assert device.status()['final']


def _reach_tau(ros_node, probe, driver, errors, tau):
    """Spin until the driver's states reach ``tau``; the index of the first state counted.

    A stall of the machine longer than the driver's read timeout (a slow host stops the
    device too) is the fault path doing its work, not a failure of the loop: then, once, the
    driver is configured and activated again on the same device (shown as a RetriedAttempt),
    and the states count from there. ``errors`` (the ERROR reports seen) is emptied then.
    """
    from lifecycle_client import change_state
    since = 0
    for attempt in 1, 2:
        if spin_until(ros_node, lambda: probe.tau_after(since, tau) or errors, 60.0) \
                and not errors:
            return since
        fault = driver.status().get('fault') or ''
        if attempt == 2 or 'no sample from the device' not in fault:
            pytest.fail(probe.report(f'the driver did not reach tau {tau:g}'), pytrace=False)
        report_failed_attempt('a driver on a live device', attempt, 2, fault)
        assert spin_until(ros_node, lambda: lifecycle_state(ros_node, 'truss_plant')
                          == 'unconfigured', 10.0), probe.report('the driver did not end up '
                                                                 'unconfigured')
        errors.clear()
        since = len(probe.states)
        assert change_state(ros_node, 'truss_plant', 'configure')
        assert change_state(ros_node, 'truss_plant', 'activate')
    return since


def test_fuzzy_control_converges_over_udp_and_a_killed_device_stops_the_driver(
        ros_node, udp_loop, truss_device):
    """Check that control converges over UDP and that a killed device stops the driver.

    Realtime at 1 kHz: the fuzzy controller holds x_d through driver_node + truss_device;
    kill -9 of the device: the driver's read times out (AdapterError naming the device),
    /diagnostics says ERROR within 100 ms, the driver ends unconfigured and publishes no
    more states, the controller goes to the safe command; a new device on the same port,
    the driver configured and activated again (lifecycle services), the same controller
    converges again.
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from lifecycle_client import change_state, get_state
    errors = []
    ros_node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda msg: errors.extend(time.monotonic() for st in msg.status
                                  if st.name == '/truss_plant'
                                  and st.level == DiagnosticStatus.ERROR), 10)
    probe = Probe(ros_node)
    device, driver = udp_loop(device_name='truss_device_1')
    probe.watched = [device.proc, driver]
    since = _reach_tau(ros_node, probe, driver, errors, 50.0)
    probe.converged(since)
    assert all(s.fault == '' for s in probe.statuses[-100:])
    assert not errors, 'the driver reported ERROR before the kill'

    kill9(device.proc)
    killed = time.monotonic()
    probe.spin_until(lambda: errors, 10.0, 'the driver sent no ERROR on /diagnostics')
    # the read timeout plus the way here; arrival at this probe is later than the
    # driver's report, so this bounds the driver's own delay from above
    assert errors[0] - killed < 0.1 + 0.05, f'ERROR {errors[0] - killed:.3f} s after the kill'
    reason = driver.status()['fault'].split('AdapterError: ', 1)[-1]
    assert reason.startswith(f'no sample from the device at {device.address} for '), reason
    assert f'(device_read_timeout {READ_TIMEOUT:g} s' in reason
    assert get_state(ros_node, 'truss_plant') == 'unconfigured'
    probe.spin_until(lambda: len(probe.statuses) > 5 and all(
        s.fault == 'state_stale' and s.force == 0.0 for s in probe.statuses[-5:]), 5.0,
        'the controller did not go to the safe command')
    probe.spin_until(lambda: time.monotonic() - probe.arrivals[-1] > 0.5, 5.0,
                     'the driver went on publishing')
    # after the kill the driver held the last sample (the same state) until the read timeout
    held = [(s.x, s.x_dot, s.force) for s in probe.states]
    run = len(list(next(itertools.groupby(reversed(held)))[1]))
    assert 1 <= run <= 150, f'the last sample was published {run} times (0.07 s: ~70)'

    # the rig comes back: configure and activate the same driver, the same controller
    port = int(device.address.rsplit(':', 1)[1])
    device = truss_device('truss_device_2', SECONDS_PER_TAU_1KHZ, port)
    probe.watched = [device.proc, driver]
    since = len(probe.states)
    assert change_state(ros_node, 'truss_plant', 'configure')
    assert change_state(ros_node, 'truss_plant', 'activate')
    probe.spin_until(lambda: probe.tau_after(since, 40.0), 60.0,
                     'the reconfigured driver did not reach tau 40')
    probe.converged(since)
    assert driver.stop() == 0               # its fault was recovered: exit code 0


def test_a_restarted_device_is_taken_at_once_with_device_restart_resync(
        ros_node, udp_loop, truss_device):
    """Check that with device_restart resync a restarted device is taken at once.

    device_restart resync (and a read timeout longer than the restart takes): kill -9 of
    truss_device and a new one on its port; the driver holds the last sample meanwhile, then
    reads the new session (x back at its initial 0.3) and the loop converges again, all
    without a fault.
    """
    probe = Probe(ros_node)
    device, driver = udp_loop('-p', 'device_restart:=resync', '-p', 'device_read_timeout:=10.0',
                              device_name='truss_device_1')
    probe.watched = [device.proc, driver]
    probe.spin_until(lambda: probe.tau_after(0, 30.0), 60.0, 'the driver did not reach tau 30')
    probe.converged(0, tolerance=0.05)
    driver_address = device.driver()
    kill9(device.proc)
    killed_at = len(probe.states)
    port = int(device.address.rsplit(':', 1)[1])
    device = truss_device('truss_device_2', SECONDS_PER_TAU_1KHZ, port)
    probe.watched = [device.proc, driver]
    assert device.driver() == driver_address
    assert spin_until(ros_node, lambda: any(abs(s.x - 0.3) < 0.01
                                            for s in probe.states[killed_at:]), 10.0), \
        (f'the driver did not take the restarted device: {len(probe.states) - killed_at} '
         f'states since the kill, x from {min(s.x for s in probe.states[killed_at:]):.4g} to '
         f'{max(s.x for s in probe.states[killed_at:]):.4g}')
    restart = next(i for i in range(killed_at, len(probe.states))
                   if abs(probe.states[i].x - 0.3) < 0.01)
    target = probe.states[restart].tau + 40.0
    probe.spin_until(lambda: probe.tau_after(restart, target), 60.0,
                     'the driver did not go on for 40 tau after the restart')
    _assert_increasing(probe.states[killed_at - 100:])
    probe.converged(restart)
    assert driver.status()['fault'] is None and driver.poll() is None


def test_a_device_stopped_for_half_a_second_is_ridden_through_and_holds_no_stale_force(
        ros_node, udp_loop):
    """Check that a device stopped for half a second is ridden through, no stale force held.

    SIGSTOP of truss_device for 0.5 s, then SIGCONT, with device_read_timeout 1 s: the
    driver keeps its rate, publishing the held sample (x frozen) during the stall; the
    device, resumed, catches up its steps and zeroes the force of those that its command
    timeout (0.1 s) says are stale; the loop converges again.
    """
    probe = Probe(ros_node)
    device, driver = udp_loop('-p', 'device_read_timeout:=1.0')
    probe.watched = [device.proc, driver]
    probe.spin_until(lambda: probe.tau_after(0, 40.0), 60.0, 'the driver did not reach tau 40')
    lapses_before = device.counter('command_lapses')
    device.proc.process.send_signal(signal.SIGSTOP)
    stopped_at = len(probe.states)
    stopped = time.monotonic()
    spin_until(ros_node, lambda: time.monotonic() - stopped >= 0.5, 1.0)   # the stall itself
    device.proc.process.send_signal(signal.SIGCONT)
    # resumed, the device zeroes the force of the stalled steps past its command timeout
    lapsed = spin_until(ros_node,
                        lambda: device.counter('command_lapses') > lapses_before, 2.0)
    since = len(probe.states)
    target = probe.states[-1].tau + 30.0
    probe.spin_until(lambda: probe.tau_after(since, target), 60.0,
                     'the driver did not go on for 30 tau after the stall')
    # the steps over which x stood still (by step index: a state the probe missed under load
    # does not shorten it)
    runs = itertools.groupby(probe.states[stopped_at - 100:], key=lambda s: s.x)
    frozen = max(run[-1].step - run[0].step + 1 for run in (list(r) for _, r in runs))
    assert 300 <= frozen <= 800, f'x stood still for {frozen} steps (0.5 s at 1 kHz: ~500)'
    _assert_increasing(probe.states[stopped_at - 100:])
    assert lapsed, f'the device did not zero the force of the stalled steps:\n{device.log()}'
    # after the outage the commands apply again (only their return clears command_stale)
    assert device.status()['command_stale'] is False, device.status()
    assert driver.status()['fault'] is None
    probe.converged(since)
