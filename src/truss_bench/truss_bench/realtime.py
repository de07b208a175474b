"""Section 3, realtime over ROS: plant at 1 kHz, control at 200 Hz.

For ``duration`` (10 s): achieved rates; period jitter by the publishers' write timestamps
(the nodes' own timing), by the middleware's arrival timestamps and at this process's
callback; state-to-command latency (the plant's write of a state to the arrival of its
command); late cycles from the nodes' counters at shutdown (their status files).
"""

from dataclasses import dataclass
import math
import os
import tempfile
import time

import numpy as np

from truss_bench.common import PAPER_YAML, fmt, paper_case, percentiles_us, ros_environment
from truss_bench.probes import TopicRecorder
from truss_plant.core.model import decimation
from truss_runtime.processes import NodeProcess, status_path_for

KEY = 'realtime'
TITLE = '3. Realtime over ROS: plant 1 kHz, control 200 Hz'
WARMUP = 0.5            # s of running before the window measured


@dataclass(frozen=True)
class Options:
    """The window of section 3: seconds measured after the warm-up."""

    duration: float = 10.0


def _node(name: str, package: str, executable: str, args: list, logs: str) -> NodeProcess:
    log = os.path.join(logs, f'{name}.log')
    return NodeProcess(name, package, executable, args, log, status_path_for(log))


def run(opts: Options) -> dict:
    """Measure achieved rates, period jitter, state-to-command latency, late cycles."""
    ros_environment()
    plant, cfg = paper_case('fuzzy')
    seconds_per_tau = 0.001 / plant.step_size            # one plant step = 1 ms
    state_period = plant.step_size * seconds_per_tau
    command_period = state_period * decimation(plant.plant_rate_factor,
                                               cfg.control_rate_factor)
    args = ['--params-file', PAPER_YAML, '-p', 'time_mode:=realtime',
            '-p', f'seconds_per_tau:={seconds_per_tau!r}']
    result = {'case': f'config/paper.yaml, mode fuzzy, time_mode realtime, seconds_per_tau '
                      f'{seconds_per_tau:.6g} (plant step 1 ms), {opts.duration:g} s window '
                      f'after {WARMUP:g} s of running',
              'seconds_per_tau': seconds_per_tau, 'duration': opts.duration}
    recorder = TopicRecorder()
    with tempfile.TemporaryDirectory(prefix='bench_realtime_') as logs:
        nodes = [_node('controller', 'fuzzy_fl_controller', 'controller_node', args, logs),
                 _node('plant', 'truss_plant', 'plant_node',
                       args + ['-p', 'expected_subscribers:=2'], logs)]
        t_run = time.perf_counter()
        try:
            for node in nodes:
                node.start()
            if not recorder.ros.spin_for(30.0, lambda: len(recorder.commands) > 0):
                raise RuntimeError('realtime: no command within 30 s:\n'
                                   + nodes[1].log_tail() + nodes[0].log_tail())
            t_start = time.perf_counter_ns() + int(WARMUP * 1e9)
            t_end = t_start + int(opts.duration * 1e9)
            recorder.ros.spin_for(WARMUP + opts.duration + 0.2,
                                  lambda: time.perf_counter_ns() > t_end + int(0.1e9))
        finally:
            codes = {node.name: node.stop() for node in reversed(nodes)
                     if node.process is not None}
            result['run_seconds'] = time.perf_counter() - t_run
            recorder.close()
        counters = {node.name: node.status().get('counters', {}) for node in nodes}
    result['exit_codes'] = codes
    result['counters'] = counters
    result['late_cycles'] = {name: counters[name].get('late_cycles') for name in counters}
    # columns: callback (perf_counter), step, source (publisher's write), received (middleware)
    states = np.array(recorder.states, dtype=np.int64).reshape(-1, 4)
    commands = np.array(recorder.commands, dtype=np.int64).reshape(-1, 4)
    for key, topic, rows, nominal in (('state', '/truss/state', states, state_period),
                                      ('command', '/truss/force_command', commands,
                                       command_period)):
        window = rows[(rows[:, 0] >= t_start) & (rows[:, 0] < t_end)]

        def jitter(column, window=window, nominal=nominal):
            return percentiles_us(np.abs(np.diff(window[:, column]) - nominal * 1e9))
        result[key] = {'topic': topic, 'nominal_hz': 1.0 / nominal,
                       'received': int(len(window)), 'rate_hz': len(window) / opts.duration,
                       'jitter': jitter(2), 'jitter_received': jitter(3),
                       'jitter_probe_callback': jitter(0)}
    in_window = commands[(commands[:, 0] >= t_start) & (commands[:, 0] < t_end)]
    index = np.searchsorted(states[:, 1], in_window[:, 1], side='right') - 1
    matched = ((index >= 0) & (states[np.maximum(index, 0), 1] == in_window[:, 1])
               if len(states) else np.zeros(len(in_window), dtype=bool))
    # the state's write by the plant to the command's arrival, through the controller
    result['latency'] = percentiles_us(in_window[matched, 3] - states[index[matched], 2])
    result['latency_unmatched'] = int(np.count_nonzero(~matched))
    return result


def table(r: dict) -> str:
    """Return rates and jitter per topic, state-to-command latency, late cycles."""
    lines = [f"case: {r['case']}",
             '| topic | nominal Hz | achieved Hz | period jitter p50 / p99 / max us '
             '(publisher) | p99 at arrival (middleware) | p99 at this probe\'s callback |',
             '|---|---|---|---|---|---|']
    for topic in ('state', 'command'):
        t = r[topic]
        j = t['jitter']
        lines.append(f"| {t['topic']} | {t['nominal_hz']:.0f} | {t['rate_hz']:.1f} | "
                     f"{fmt(j['p50_us'])} / {fmt(j['p99_us'])} / {fmt(j['max_us'])} | "
                     f"{fmt(t['jitter_received']['p99_us'])} | "
                     f"{fmt(t['jitter_probe_callback']['p99_us'])} |")
    lat = r['latency']
    lines += [f"state-to-command latency (the plant's write of a state to the arrival here of "
              f"the command computed from it, "
              f"{lat['count']} commands): p50 {fmt(lat['p50_us'])} us, p99 "
              f"{fmt(lat['p99_us'])} us, max {fmt(lat['max_us'])} us; commands whose state "
              f"was not seen: {r['latency_unmatched']}",
              f"late cycles (nodes' shutdown lines, whole run of {r['run_seconds']:.1f} s with "
              f"start-up: {r['counters']['plant'].get('published')} states published): plant "
              f"{r['late_cycles']['plant']}, controller {r['late_cycles']['controller']}; "
              'p99 jitter target < 1000 us: '
              + ', '.join(f"{r[k]['topic']} "
                          + ('met' if (r[k]['jitter']['p99_us'] or math.inf) < 1000 else 'NOT met')
                          for k in ('state', 'command')),
              'Period jitter = |interval - nominal| between consecutive messages, by the '
              "publisher's write timestamps (the node's own timing; the target applies to "
              "it), by the middleware's arrival timestamps, and at this probe's Python "
              'callback (which adds its own executor). The '
              "latency includes the wait for the controller's next period, which is not in phase "
              'with the plant (0 to 1 ms: it takes the newest state). Limits: '
              "the plant's and controller's loops are Python threads (RateLoop, SCHED_FIFO at "
              'thread_priority where the OS allows it) that share the interpreter lock with '
              "their executor's callbacks; no CPU isolation, two cores shared with the other "
              'load. The plant catches up missed ticks by publishing several states at once '
              '(a late cycle), which shows as near-zero and double-period inter-arrivals.']
    return '\n'.join(lines)
