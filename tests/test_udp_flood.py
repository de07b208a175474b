"""Garbage on the UDP link and a stranger at the actuator: driver_node and truss_device, 1 kHz.

Processes on the host (tests/udp_flood.py, one per end) flood both ends at 10 times the
plant rate with what they must reject. The states keep their rate and period error: the
driver's own counters over a second of /diagnostics inside the flood, against the second
before it in the same run. The device never takes the stranger for its driver, and every
datagram of the flood is counted (the driver's on /diagnostics, the device's in its status
file) or was dropped by the kernel (its drop count of the socket, /proc/net/udp).
"""

import json
import os
import subprocess
import sys

import pytest
from test_udp_device import READ_TIMEOUT, SECONDS_PER_TAU_1KHZ, _realtime, _start_driver

from conftest import ROOT, report_failed_attempt, spin_until

FLOODER = os.path.join(ROOT, 'tests', 'udp_flood.py')
FLOOD_RATE = 10 * 1000.0               # datagrams per second at each end: 10x the plant rate
FLOOD_SECONDS = 2.5                    # holds a whole second of /diagnostics (1 Hz)
ATTEMPTS = 3                           # floods, while a loaded machine spoils the comparison
REJECTED = ('malformed', 'unauthenticated', 'foreign')
# what the flood's datagrams are counted as: unkeyed, the stranger's own packets are foreign;
# keyed, nothing of the stranger's gets that far (no key: unauthenticated)
CATCHES = {False: ('malformed', 'foreign'), True: ('malformed', 'unauthenticated')}


def udp_drops(port):
    """Return the kernel's count of datagrams dropped at the UDP socket bound to ``port``."""
    with open('/proc/net/udp') as f:
        for line in f.readlines()[1:]:
            fields = line.split()
            if int(fields[1].split(':')[1], 16) == port:
                return int(fields[-1])
    raise AssertionError(f'no UDP socket on port {port}')


class DriverDiagnostics:
    """The driver's /diagnostics: (stamp in wall s, values) of each publication."""

    def __init__(self, ros_node):
        from diagnostic_msgs.msg import DiagnosticArray
        self.node = ros_node
        self.reports = []
        ros_node.create_subscription(DiagnosticArray, '/diagnostics', self._on_array, 10)

    def _on_array(self, msg):
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self.reports.extend((stamp, {kv.key: kv.value for kv in st.values})
                            for st in msg.status if st.name == '/truss_plant')

    def wait_after(self, t, what):
        """Spin until a report stamped after wall time ``t``; return the reports so far."""
        assert spin_until(self.node, lambda: self.reports and self.reports[-1][0] > t, 10.0), \
            f'no /diagnostics of the driver after {what}'
        return self.reports

    def stepping(self):
        """Return True once two reports came since the driver began publishing states."""
        return sum(int(values['published']) > 0 for _, values in self.reports) >= 2


def loop_timing(earlier, later):
    """Return (state rate in Hz, fresh fraction, late fraction) between two reports.

    From the driver's counters: states published per second of the reports' stamps; the
    fraction of those states that carried a new sample of the rig (not ``samples_repeated``,
    the held one); the fraction that a late tick published (``late_cycles``: a tick at
    least one period late, which catches up the steps due).
    """
    (t0, a), (t1, b) = earlier, later
    published = int(b['published']) - int(a['published'])
    if published <= 0:
        return 0.0, 0.0, 1.0
    delta = {k: int(b[k]) - int(a[k]) for k in ('samples_repeated', 'late_cycles')}
    return (published / (t1 - t0), 1.0 - delta['samples_repeated'] / published,
            delta['late_cycles'] / published)


def _flood(ros_node, driver_address, device_address, keyed):
    """Flood both ends, one process each (udp_flood.py); return their reports by end.

    The test's node spins meanwhile, taking the /diagnostics.
    """
    floods = {end: subprocess.Popen(
        [sys.executable, FLOODER, '--to', end, '--address', address, '--rate', str(FLOOD_RATE),
         '--duration', str(FLOOD_SECONDS), *(['--keyed'] if keyed else [])],
        stdout=subprocess.PIPE, text=True)
        for end, address in (('driver', driver_address), ('device', device_address))}
    spin_until(ros_node, lambda: all(p.poll() is not None for p in floods.values()), 30.0)
    reports = {}
    for end, flooding in floods.items():
        out, _ = flooding.communicate(timeout=10)
        assert flooding.returncode == 0
        reports[end] = json.loads(out)
    return reports


def _compare(reports, flood):
    """Return what the flood changed beyond the tolerances (empty: nothing).

    The second of /diagnostics before the flood against the first whole second inside it.
    What a loaded machine makes of a flood (a starved flooder below 80 % of its rate) is a
    problem too: a retry. Fresh samples may halve, late ticks grow by a tenth of the states
    (the p90 of the period error by one period).
    """
    problems = []
    for end, report in flood.items():
        rate = report['sent'] / (report['end'] - report['start'])
        if rate < 0.8 * FLOOD_RATE:
            problems.append(f'the flood of the {end} reached {rate:.0f}/s')
    start = max(r['start'] for r in flood.values())
    end = min(r['end'] for r in flood.values())
    before = [i for i in range(1, len(reports)) if reports[i][0] <= start]
    inside = [i for i in range(1, len(reports)) if reports[i - 1][0] >= start
              and reports[i][0] <= end]
    if not (before and inside):
        return problems + ['no whole second of /diagnostics before and inside the flood']
    quiet = loop_timing(reports[before[-1] - 1], reports[before[-1]])
    flooded = loop_timing(reports[inside[0] - 1], reports[inside[0]])
    (quiet_rate, quiet_fresh, quiet_late), (rate, fresh, late) = quiet, flooded
    if not rate >= 0.99 * quiet_rate:
        problems.append(f'{rate:.1f} states/s in the flood, {quiet_rate:.1f} before')
    if not fresh >= quiet_fresh / 2:
        problems.append(f'fresh samples {fresh:.1%} in the flood, {quiet_fresh:.1%} before')
    if not late <= quiet_late + 0.1:
        problems.append(f'late ticks {late:.1%} in the flood, {quiet_late:.1%} before')
    return problems


@pytest.mark.parametrize('keyed', [False, True], ids=['unkeyed', 'keyed'])
def test_a_flood_at_ten_times_the_plant_rate_changes_nothing_but_the_counters(
        ros_node, truss_device, node_processes, tmp_path, keyed):
    """Check that a flood of garbage and a stranger's packets change nothing but counters.

    Unkeyed and keyed (a key file for both ends): random bytes, truncated packets, wrong
    magic and version, a stranger's well-formed packets (force 7.25 to the device, samples to
    the driver, its RELEASE) and, keyed, packets under another key, 10 000 a second at each
    end while the fuzzy controller runs the truss. Nothing crashes, no read fails, the device
    never takes the stranger for its driver (none of its samples goes to it), the states'
    rate, fresh samples and late ticks stay as in the second before the flood, and every
    datagram of the flood is counted by its end or dropped by the kernel.
    """
    device_args, driver_args = (), ()
    if keyed:
        key_file = tmp_path / 'truss.key'
        key_file.write_text(os.urandom(32).hex() + '\n')
        os.chmod(key_file, 0o600)
        device_args, driver_args = ('--key-file', str(key_file)), ('-p', f'key_file:={key_file}')
    diagnostics = DriverDiagnostics(ros_node)
    device = truss_device('truss_device', SECONDS_PER_TAU_1KHZ, 0, *device_args)
    node_processes('fuzzy_fl_controller', 'controller_node', *_realtime(SECONDS_PER_TAU_1KHZ))
    driver = _start_driver(node_processes, device, SECONDS_PER_TAU_1KHZ,
                           '-p', 'expected_subscribers:=1',
                           '-p', f'device_read_timeout:={READ_TIMEOUT}', *driver_args)
    assert spin_until(ros_node, diagnostics.stepping, 60.0), 'the driver did not step'
    driver_address = device.driver()
    sent = {'driver': 0, 'device': 0}
    for attempt in range(1, ATTEMPTS + 1):
        flood = _flood(ros_node, driver_address, device.address, keyed)
        sent = {end: sent[end] + flood[end]['sent'] for end in sent}
        assert driver.status()['fault'] is None and driver.poll() is None, driver.log_tail()
        end = max(report['end'] for report in flood.values())
        problems = _compare(diagnostics.wait_after(end, 'the flood'), flood)
        if not problems:
            break
        assert attempt < ATTEMPTS, '; '.join(problems)
        report_failed_attempt('the flood of the UDP link', attempt, ATTEMPTS, '; '.join(problems))
        diagnostics.wait_after(end + 1.0, 'a second without the flood')
    assert flood['driver']['received'] == flood['device']['received'] == 0, \
        'the stranger got samples'
    assert driver.status()['fault'] is None and driver.poll() is None
    # every datagram of the flood is counted (the driver's on /diagnostics) or was dropped:
    # a report a second after the flood has all of them
    values = diagnostics.wait_after(end + 1.0, 'the flood')[-1][1]
    counted = {k: int(values[k]) for k in REJECTED}
    assert all(counted[k] for k in CATCHES[keyed]), counted
    drops = udp_drops(int(driver_address.rsplit(':', 1)[1]))
    assert sent['driver'] - drops <= sum(counted.values()) <= sent['driver'], (counted, drops)
    drops = udp_drops(int(device.address.rsplit(':', 1)[1]))
    assert driver.stop() == 0               # the driver first: a device gone is its fault
    assert device.proc.stop() == 0
    final = device.status()['counters']
    assert final['driver_sessions'] == 1, final                 # the stranger never took it
    counted = {k: final[k] for k in REJECTED}
    assert all(counted[k] for k in CATCHES[keyed]), counted
    assert sent['device'] - drops <= sum(counted.values()) <= sent['device'], (counted, drops)
