"""The realtime loops of plant and controller: their rates and their SCHED_FIFO priorities."""

import os

import numpy as np
import pytest

from conftest import PAPER_YAML, report_failed_attempt, spin_until

# h = pi / 500 tau per plant step; this scale makes it 1 ms of wall time (plant at 1 kHz)
SECONDS_PER_TAU_1KHZ = 0.001 / (np.pi / 500.0)


def _sched_fifo_refused():
    """Why this process may not use SCHED_FIFO, or None (then it is back at SCHED_OTHER)."""
    from truss_runtime.rate_loop import set_thread_priority
    refused = set_thread_priority(1)
    if refused is None:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return refused


def test_realtime_rates_hold_within_two_percent(ros_node, node_processes, tmp_path):
    """Check that the realtime rates of plant and controller hold within 2 % over 5 s.

    The realtime plant publishes at 1 kHz and the controller at 200 Hz, within 2 % over 5 s.
    Their loops run under SCHED_FIFO where the OS allows it, as on a loaded machine they must
    (thread_priority). The rates are the nodes' own: their message counters over the
    stamps of two /diagnostics samples 5 s apart, both taken by the node at once, so a probe
    starved of CPU (which receives fewer messages than are sent) cannot shift them.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    priority = 0 if _sched_fifo_refused() else 50
    args = ['--params-file', PAPER_YAML, '-p', 'time_mode:=realtime',
            '-p', f'seconds_per_tau:={SECONDS_PER_TAU_1KHZ!r}',
            '-p', f'thread_priority:={priority}']
    counter = {'truss_plant': 'published', 'fuzzy_fl_controller': 'commands'}
    samples = {name: [] for name in counter}           # (stamp seconds, count)

    def on_diagnostics(msg):
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        for status in msg.status:
            for name, key in counter.items():
                if status.name.endswith(name):
                    value = {kv.key: kv.value for kv in status.values}[key]
                    samples[name].append((stamp, int(value)))
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 50)
    node_processes('fuzzy_fl_controller', 'controller_node', *args)
    node_processes('truss_plant', 'plant_node', *args, '-p', 'expected_subscribers:=1')

    def window(name, k):
        """Window k (0, 1) of 5 s past start-up (100 counted): its first and last sample."""
        running = [s for s in samples[name] if s[1] > 100]
        edges = [s for s in running if running and s[0] >= running[0][0] + 5.0 * k]
        later = [s for s in edges if s[0] >= edges[0][0] + 5.0] if edges else []
        return (edges[0], later[0]) if later else None

    def rates(k):
        assert spin_until(ros_node, lambda: all(window(n, k) for n in counter), 40.0), \
            f'no 5 s window {k} of counters on /diagnostics within 40 s: {samples}'
        return {name: (n1 - n0) / (t1 - t0)
                for name, ((t0, n0), (t1, n1)) in ((n, window(n, k)) for n in counter)}
    nominal = {'truss_plant': 1000.0, 'fuzzy_fl_controller': 200.0}
    # a loaded machine (other realtime loops at the same priority) can cost a window its
    # rate: one more window is measured then, and the failed one reported
    measured = rates(0)
    if any(measured[n] != pytest.approx(nominal[n], rel=0.02) for n in nominal):
        report_failed_attempt('realtime rates', 1, 2, f'{measured} (nominal {nominal})')
        measured = rates(1)
    for name in nominal:
        assert measured[name] == pytest.approx(nominal[name], rel=0.02), \
            f'{name} (thread_priority {priority}): {measured}'


def _fifo_priorities(pid: int) -> list:
    """Return the SCHED_FIFO rt priorities of the threads of process ``pid``, highest first.

    They come from /proc stat fields 40 and 41: rt_priority, policy 1 (SCHED_FIFO).
    """
    found = []
    for tid in os.listdir(f'/proc/{pid}/task'):
        with open(f'/proc/{pid}/task/{tid}/stat', encoding='ascii') as f:
            fields = f.read().rsplit(')', 1)[1].split()
        if fields[38] == '1':
            found.append(int(fields[37]))
    return sorted(found, reverse=True)


@pytest.mark.skipif(not hasattr(os, 'sched_setscheduler'), reason='Linux scheduling API')
def test_realtime_loops_run_under_sched_fifo_at_thread_priority(ros_node, node_processes):
    """Check that each node's loop runs under SCHED_FIFO at thread_priority.

    thread_priority P > 0 puts each node's loop thread under SCHED_FIFO at P and its
    executor's threads at P - 1 (where the OS allows it; else the node warns), 0 none;
    either way the loop runs.
    """
    from truss_msgs.msg import ForceCommand
    from truss_runtime.contract import COMMAND, LOOP_QOS
    refused = _sched_fifo_refused()
    allowed = refused is None
    args = ['--params-file', PAPER_YAML, '-p', 'time_mode:=realtime']
    commands = []
    ros_node.create_subscription(ForceCommand, COMMAND.name, commands.append, LOOP_QOS)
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
    if not allowed:
        pytest.skip(f'SCHED_FIFO refused here ({refused}): the loops ran and warned, but '
                    'their FIFO priorities were not checked')
