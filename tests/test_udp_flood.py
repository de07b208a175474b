"""Garbage on the UDP link and a stranger at the actuator: driver_node and truss_device, 1 kHz.

A process on the host (tests/udp_flood.py) floods both ends at 10 times the plant rate with
what they must reject; the states keep their rate and period error (against a window without
the flood in the same run), the stranger's force never reaches the truss and no sample
reaches the stranger, and every datagram of the flood is counted (/diagnostics, the status
files) or was dropped by the kernel (its drop count of the socket, /proc/net/udp).
"""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from test_udp_device import READ_TIMEOUT, SECONDS_PER_TAU_1KHZ, _realtime, _start_driver

from conftest import ROOT, report_failed_attempt, spin_until

FLOODER = os.path.join(ROOT, 'tests', 'udp_flood.py')
PERIOD = 1e-3                          # s: the plant's step at SECONDS_PER_TAU_1KHZ
FLOOD_RATE = 10 * 1000.0               # datagrams per second at each end: 10x the plant rate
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


def _stamp(state):
    return state.header.stamp.sec + 1e-9 * state.header.stamp.nanosec


def timing(states, start, end):
    """Return (states, step rate in Hz, fraction of fresh samples, p90 period error in s).

    Of the states stamped (wall time) in [start, end]: their number, the steps per second of
    their stamps; among consecutive steps, the fraction whose x, x_dot changed (a sample the
    rig sent since, not the held one) and the 90th percentile of |stamp difference - period|.
    """
    window = [s for s in states if start <= _stamp(s) <= end]
    if len(window) < 3:
        return len(window), math.nan, math.nan, math.nan
    stamps = np.array([_stamp(s) for s in window])
    steps = np.array([s.step for s in window])
    samples = np.array([(s.x, s.x_dot) for s in window])
    consecutive = np.diff(steps) == 1
    fresh = np.any(np.diff(samples, axis=0) != 0, axis=1)[consecutive]
    error = np.abs(np.diff(stamps)[consecutive] - PERIOD)
    return (len(window), (steps[-1] - steps[0]) / (stamps[-1] - stamps[0]),
            float(np.mean(fresh)), float(np.percentile(error, 90)))


def _flood(ros_node, driver_address, device_address, keyed):
    """Flood both ends for 1 s from a process of its own; return its report (udp_flood.py).

    The test's node spins meanwhile, taking the states.
    """
    flooding = subprocess.Popen(
        [sys.executable, FLOODER, '--driver', driver_address, '--device', device_address,
         '--rate', str(FLOOD_RATE), '--duration', '1.0', *(['--keyed'] if keyed else [])],
        stdout=subprocess.PIPE, text=True)
    spin_until(ros_node, lambda: flooding.poll() is not None, 20.0)
    out, _ = flooding.communicate(timeout=10)
    assert flooding.returncode == 0
    return json.loads(out)


def _compare(quiet, flooded, flood):
    """Return what the flood changed beyond the tolerances (empty: nothing).

    ``quiet`` and ``flooded`` are the :func:`timing` of the second before the flood and of
    the flood. What a loaded machine makes of a window (a starved flooder below 80 % of its
    rate, a starved probe that got less than a fifth of the states) is a problem too: a retry.
    The period error may grow by one period (a tick late by one more step, caught up).
    """
    seconds = flood['end'] - flood['start']
    rate = min(flood['sent'].values()) / seconds
    problems = [f'the flood reached {rate:.0f}/s'] if rate < 0.8 * FLOOD_RATE else []
    for (count, *_), span in ((quiet, 1.0), (flooded, seconds)):
        if count < 0.2 * span / PERIOD:
            problems.append(f'the probe got {count} states in {span:.2f} s')
    (_, quiet_rate, quiet_fresh, quiet_error), (_, rate, fresh, error) = quiet, flooded
    if not rate >= 0.99 * quiet_rate:
        problems.append(f'step rate {rate:.1f} Hz in the flood, {quiet_rate:.1f} Hz before')
    if not fresh >= quiet_fresh / 2:
        problems.append(f'fresh samples {fresh:.1%} in the flood, {quiet_fresh:.1%} before')
    if not error <= quiet_error + PERIOD:
        problems.append(f'p90 period error {error * 1e3:.2f} ms in the flood, '
                        f'{quiet_error * 1e3:.2f} ms before')
    return problems


@pytest.mark.parametrize('keyed', [False, True], ids=['unkeyed', 'keyed'])
def test_a_flood_at_ten_times_the_plant_rate_changes_nothing_but_the_counters(
        ros_node, truss_device, node_processes, tmp_path, keyed):
    """Check that a flood of garbage and a stranger's packets change nothing but counters.

    Unkeyed and keyed (a key file for both ends): random bytes, truncated packets, wrong
    magic and version, a stranger's well-formed packets (force 7.25 to the device, samples to
    the driver, its RELEASE) and, keyed, packets under another key, 10 000 a second at each
    end for 1 s while the fuzzy controller runs the truss. Nothing crashes, no read fails,
    the stranger's force is in no state and no sample goes to it, the driver's step rate,
    fresh samples and p90 period error stay as in the second before the flood, and every
    datagram of the flood is counted by its end or dropped by the kernel.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from udp_flood import STRANGER_FORCE
    device_args, driver_args = (), ()
    if keyed:
        key_file = tmp_path / 'truss.key'
        key_file.write_text(os.urandom(32).hex() + '\n')
        os.chmod(key_file, 0o600)
        device_args, driver_args = ('--key-file', str(key_file)), ('-p', f'key_file:={key_file}')
    from truss_msgs.msg import TrussState
    from truss_runtime.contract import MONITOR_QOS, STATE
    # best effort: a probe starved by a loaded machine misses states, it never holds the
    # driver's publisher back (a reliable one left behind makes it drop states for all)
    states = []
    ros_node.create_subscription(TrussState, STATE.name, states.append, MONITOR_QOS)
    diagnostics = []
    ros_node.create_subscription(
        DiagnosticArray, '/diagnostics', lambda msg: diagnostics.extend(
            {kv.key: kv.value for kv in st.values} for st in msg.status
            if st.name == '/truss_plant'), 10)
    device = truss_device('truss_device', SECONDS_PER_TAU_1KHZ, 0, *device_args)
    node_processes('fuzzy_fl_controller', 'controller_node', *_realtime(SECONDS_PER_TAU_1KHZ))
    driver = _start_driver(node_processes, device, SECONDS_PER_TAU_1KHZ,
                           '-p', 'expected_subscribers:=2',
                           '-p', f'device_read_timeout:={READ_TIMEOUT}', *driver_args)
    assert spin_until(ros_node, lambda: states and states[-1].tau >= 8.0, 60.0), \
        'the driver did not reach tau 8'
    driver_address = device.driver()
    sent = {'driver': 0, 'device': 0}
    for attempt in range(1, ATTEMPTS + 1):
        flood = _flood(ros_node, driver_address, device.address, keyed)
        sent = {end: sent[end] + flood['sent'][end] for end in sent}
        assert driver.status()['fault'] is None and driver.poll() is None, driver.log_tail()
        assert spin_until(ros_node, lambda: _stamp(states[-1]) > flood['end'] + 0.05, 10.0), \
            'the probe got no states stamped after the flood'
        quiet = timing(states, flood['start'] - 1.0, flood['start'])
        flooded = timing(states, flood['start'], flood['end'])
        problems = _compare(quiet, flooded, flood)
        if not problems:
            break
        assert attempt < ATTEMPTS, '; '.join(problems)
        report_failed_attempt('the flood of the UDP link', attempt, ATTEMPTS, '; '.join(problems))
        spin_until(ros_node, lambda: False, 1.0)            # a second without the flood
    reported = len(diagnostics)
    assert spin_until(ros_node, lambda: len(diagnostics) > reported + 1, 5.0), \
        'no /diagnostics after the flood'
    assert not any(abs(s.force) == STRANGER_FORCE for s in states)
    assert flood['received'] == 0, 'the stranger got samples'
    assert driver.status()['fault'] is None and driver.poll() is None
    # every datagram of the flood is counted (the driver's on /diagnostics) or was dropped
    counted = {k: int(diagnostics[-1][k]) for k in REJECTED}
    assert all(counted[k] for k in CATCHES[keyed]), counted
    drops = udp_drops(int(driver_address.rsplit(':', 1)[1]))
    assert sent['driver'] - drops <= sum(counted.values()) <= sent['driver'], (counted, drops)
    drops = udp_drops(int(device.address.rsplit(':', 1)[1]))
    assert driver.stop() == 0               # the driver first: a device gone is its fault
    assert device.proc.stop() == 0
    counted = {k: device.status()['counters'][k] for k in REJECTED}
    assert all(counted[k] for k in CATCHES[keyed]), counted
    assert sent['device'] - drops <= sum(counted.values()) <= sent['device'], (counted, drops)
