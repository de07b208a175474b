"""scripts/bench: benchmarks against the floor; writes bench/results.json and prints tables.

    bench [--sections KEY ...] [--periods P] [--round-trips N] [--messages M] [--duration S]
          [--soak-states N] [--sizes M ...] [--repeat R] [--sweep-scenarios N]
          [--methods RK45 DOP853 ...] [--quick]
          [--out FILE]

Sections are functions registered in ``BENCHMARKS`` (key, title, run, table); each run writes
its own key into the JSON (results of sections not run are kept), next to the machine state
(load average, CPU count and model, Python/numpy/scipy versions). Implemented:

* ``middleware`` (section 1): round trip between two processes with the project's messages
  (TrussState with command_requested from A, the ForceCommand of that step back from an echo
  process B), median and p99 over ``--round-trips`` (2000), for rclpy's
  SingleThreadedExecutor and EventsExecutor on either side; no-loss throughput (reliable
  KEEP_ALL, received == sent) per receiving executor (``--messages``, 20000).
* ``lockstep`` (section 2): ``run_experiment --mode lockstep`` of the paper case with the
  recorder (``--periods``, 40: 80,000 states, 16,000 control steps): wall time, real-time
  factor, messages in the MCAP; the loop time per control step over that of a bare-rclpy
  replica of the same message pattern (``bench_ros``: 5 states and /clock, command and
  status per step through three processes with the nodes' QoS, messages and executor; the
  mean of a run before and one after the loop; ``ratio_loop_to_replica``), and over section
  1's floor (the nodes' executor's median round trip x control steps; from this run, else
  from the results file).
* ``realtime`` (section 3): plant at 1 kHz, control at 200 Hz for ``--duration`` (10 s):
  achieved rates; period jitter by the publishers' write timestamps (the nodes' own timing),
  by the middleware's arrival timestamps and at this process's callback; state-to-command
  latency (the plant's write of a state to the arrival of its command); late cycles from the
  nodes' shutdown lines.
* ``soak`` (section 5, from issue 5): ``--soak-states`` (10^6) state messages of the lockstep
  paper case through plant, controller and recorder, with each process's resident memory
  sampled every second: at 5 % of the run (after start-up), at the end, its growth.
* ``core`` (section 4, the core alone): paper runs per second (config/paper.yaml, mode fuzzy,
  40 forcing periods) of the scalar core (closed_loop.simulate), of the batch engine (the
  numba kernel, JIT warm-up measured apart: cold and from the cache) at M = 1, 100, 1000,
  10000 scenarios per call, of the compiled C reference peer (tools/bench_compiled: the same
  loop in C, cc -O3 -march=native, over max(--sizes) scenarios, one core) with the engine's
  ns per scenario-step over it, and of scipy.integrate.solve_ivp closed loops (the force
  held over each control interval, so integrated interval by interval) at the tolerance that
  matches the RK4's trajectory error.
* ``sweep`` (section 6): ``scripts/sweep montecarlo`` of --sweep-scenarios (10,000) paper-case
  runs on the default LocalCluster (one worker per CPU), wall time from the call to its
  files (cluster start and JIT cache load included), against the same runs in one process and
  on a plain process pool of as many processes: ratio_dask_to_best_in_process (throughput:
  the sweep's runs from its first task to its last result against the peers' runs, none
  counting its process start or JIT load; ``ratio_all_in`` beside it counts the sweep's
  whole call) and seconds_10k_40 (the whole call, scaled to 10,000 runs x 40 periods).

The ROS sections start their processes with localhost-only discovery
(ROS_AUTOMATIC_DISCOVERY_RANGE, as scripts/env.sh sets it) in ROS_DOMAIN_ID.
"""
import argparse
from dataclasses import dataclass
import datetime
import json
import math
import os
import platform
import subprocess
import sys
import time
from typing import Callable, Dict, List, Optional

import numpy as np

from fuzzy_fl_controller.core import batch

from truss_runtime import param_files

from fuzzy_fl_controller.core.closed_loop import check_compatible, simulate
from fuzzy_fl_controller.core.control_law import FuzzyFeedbackLinearization
from truss_plant.core.model import PlantConfig, equation_of_motion, excitation

ROOT = os.environ.get('TRUSS_FUZZY_FL_ROOT') or os.getcwd()
PAPER_YAML = param_files.packaged_parameter_file('truss_bringup')   # installed config/paper.yaml
NODE_EXECUTOR = 'EventsExecutor'     # what spin_node runs the nodes on: the floor's executor


@dataclass(frozen=True)
class Benchmark:
    """One section: ``run(options) -> dict`` (JSON-able) and ``table(result) -> str``."""

    key: str
    title: str
    run: Callable[[argparse.Namespace], dict]
    table: Callable[[dict], str]


BENCHMARKS: List[Benchmark] = []


def benchmark(key: str, title: str, table: Callable[[dict], str]):
    """Decorator registering ``run`` as the section ``key``."""
    def register(run):
        BENCHMARKS.append(Benchmark(key, title, run, table))
        return run
    return register


def machine_state() -> dict:
    """What the numbers depend on: load, CPUs, versions."""
    state = {'timestamp': datetime.datetime.now().astimezone().isoformat(timespec='seconds'),
             'load_average': list(os.getloadavg()), 'cpu_count': os.cpu_count(),
             'cpu_model': _cpu_model(), 'platform': platform.platform(),
             'python': platform.python_version(), 'numpy': np.__version__}
    try:
        import scipy
        state['scipy'] = scipy.__version__
    except ImportError:
        state['scipy'] = None
    try:
        state['git_commit'] = subprocess.run(
            ['git', '-C', ROOT, 'rev-parse', '--short', 'HEAD'], capture_output=True,
            text=True, timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        state['git_commit'] = None
    return state


def _cpu_model() -> Optional[str]:
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as f:
            for line in f:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def _best_of(repeat: int, func: Callable[[], object]) -> float:
    """Smallest wall time of ``repeat`` calls (the least disturbed by other load)."""
    best = math.inf
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        func()
        best = min(best, time.perf_counter() - t0)
    return best


# ----------------------------------------------------------------- sections 1-3: over ROS


def _percentiles_us(values_ns) -> dict:
    """Median, p99, mean, min and max of nanosecond values, in microseconds."""
    v = np.asarray(values_ns, dtype=float) * 1e-3
    if not len(v):
        return {'count': 0, 'p50_us': None, 'p99_us': None, 'mean_us': None,
                'min_us': None, 'max_us': None}
    return {'count': int(len(v)), 'p50_us': float(np.median(v)),
            'p99_us': float(np.percentile(v, 99)), 'mean_us': float(np.mean(v)),
            'min_us': float(np.min(v)), 'max_us': float(np.max(v))}


def _ros_environment() -> None:
    """Localhost discovery unless the caller chose otherwise (scripts/env.sh sets it)."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def _fmt(value, spec: str = '.0f') -> str:
    return '-' if value is None else format(value, spec)


def middleware_table(r: dict) -> str:
    """Round trips per executor pair, then no-loss throughput per receiving executor."""
    lines = [f"{r['round_trips']} round trips per pair (after {r['warmup']} not counted): "
             'TrussState(command_requested=True) from process A, ForceCommand of the same '
             'step back from echo process B, one message in flight; QoS LOOP_QOS',
             '| pinging side (A) | echo side (B) | median us | p99 us | min us | max us |',
             '|---|---|---|---|---|---|']
    for pair in r['pairs']:
        lines.append(f"| {pair['ping']} | {pair['echo']} | {_fmt(pair['p50_us'])} | "
                     f"{_fmt(pair['p99_us'])} | {_fmt(pair['min_us'])} | "
                     f"{_fmt(pair['max_us'])} |")
    lines += ['', f"throughput: {r['throughput_messages']} TrussState from A (published as "
              'fast as a reliable KEEP_ALL writer takes them) to B, counted by B',
              '| receiving executor (B) | sent | received | lost | messages/s | '
              's in publish() |', '|---|---|---|---|---|---|']
    for t in r['throughput']:
        lines.append(f"| {t['executor']} | {t['sent']} | {_fmt(t['received'], 'd')} | "
                     f"{_fmt(t['lost'], 'd')} | {_fmt(t.get('messages_per_second'))} | "
                     f"{_fmt(t.get('publish_seconds'), '.2f')} |")
    lines.append(
        f"floor (A and B {r['floor_executor']}, as the project's nodes): median "
        f"{r['floor_median_us']:.0f} us (both SingleThreadedExecutor: "
        f"{_fmt(r.get('single_threaded_median_us'))} us). Limits: per message the callback "
        "and the message conversion in Python on both sides, and for the SingleThreadedExecutor "
        'its wait set, rebuilt in Python for every spin_once; far above the DDS transport. '
        "Throughput is bound by the receiver's callback rate; the publisher blocks when the "
        'writer history is full (backpressure, no loss by design). Two cores shared with the '
        'other load.')
    return '\n'.join(lines)


@benchmark('middleware', '1. Middleware: round trip and throughput between two processes',
           middleware_table)
def bench_middleware(opts) -> dict:
    """Section 1: round trip (both executors on either side) and no-loss throughput."""
    from truss_bench import ros_loop as bench_ros
    _ros_environment()
    executors = list(bench_ros.EXECUTORS)
    result = {'round_trips': opts.round_trips, 'warmup': 50,
              'throughput_messages': opts.messages, 'pairs': [], 'throughput': [],
              'echo_processes': []}
    for echo_executor in executors:
        with bench_ros.start_echo(echo_executor) as echo:
            for ping_executor in executors:
                try:
                    ns = bench_ros.measure_round_trips(ping_executor, opts.round_trips,
                                                       warmup=result['warmup'])
                    pair = {'ping': ping_executor, 'echo': echo_executor,
                            **_percentiles_us(ns)}
                except RuntimeError as exc:
                    pair = {'ping': ping_executor, 'echo': echo_executor,
                            **_percentiles_us([]), 'error': str(exc)}
                result['pairs'].append(pair)
            result['throughput'].append({'executor': echo_executor,
                                         **bench_ros.measure_throughput(opts.messages)})
        result['echo_processes'].append(echo.stop())
    medians = {p['ping']: p['p50_us'] for p in result['pairs'] if p['ping'] == p['echo']}
    result['floor_executor'] = NODE_EXECUTOR
    result['floor_median_us'] = medians[NODE_EXECUTOR]
    result['single_threaded_median_us'] = medians['SingleThreadedExecutor']
    return result


def _floor_round_trip_us(opts) -> tuple:
    """Section 1's medians (nodes' executor, SingleThreadedExecutor) and where they are from.

    From this run, else from an earlier run's results file with the same floor executor.
    """
    this_run = getattr(opts, 'results', {}).get('middleware')
    if this_run and this_run.get('floor_median_us'):
        return (this_run['floor_median_us'], this_run.get('single_threaded_median_us'),
                'section 1 of this run')
    try:
        with open(opts.out, encoding='utf-8') as f:
            earlier = json.load(f)['sections']['middleware']
        if earlier.get('floor_executor') == NODE_EXECUTOR:
            return (earlier['floor_median_us'], earlier.get('single_threaded_median_us'),
                    f"section 1 of an earlier run ({earlier['timestamp']})")
    except (OSError, ValueError, KeyError):
        pass
    return None, None, 'section 1 not run'


def lockstep_table(r: dict) -> str:
    """Wall time, real-time factor, message counts and the ratio to the round-trip floor."""
    ratio = r['ratio_loop_to_floor']
    lines = [f"case: {r['case']}",
             '| quantity | value | floor / expected |', '|---|---|---|',
             f"| wall time, whole run_experiment (start-up, discovery, shutdown, reading) | "
             f"{r['wall_seconds']:.2f} s | |",
             f"| loop time (first to last state received by the recorder) | "
             f"{r['loop_seconds']:.2f} s | {_fmt(r['floor_seconds'], '.2f')} s = "
             f"{r['control_steps']} control steps x {_fmt(r['floor_round_trip_us'])} us |",
             f"| loop time per control step / replica's (target <= 1.25) | "
             f"{_fmt(r.get('ratio_loop_to_replica'), '.2f')} | "
             f"{_fmt(r.get('loop_us_per_step'))} us / {_fmt(r.get('replica_us_per_step'))} "
             f"us: {_replica_note(r.get('replica'))} |",
             f"| loop time / floor (target <= 1.5) | {_fmt(ratio, '.2f')} | "
             f"floor: {r['floor_executor']} round trip, from {r['floor_source']} |",
             f"| loop time / SingleThreadedExecutor floor | "
             f"{_fmt(r.get('ratio_loop_to_single_threaded_floor'), '.2f')} | "
             f"{_fmt(r.get('single_threaded_round_trip_us'))} us per round trip |",
             f"| real-time factor (simulated {r['simulated_seconds']:.1f} s / loop time) | "
             f"{r['real_time_factor_loop']:.1f} | whole run: {r['real_time_factor_wall']:.1f} |",
             f"| control steps per second of loop time | "
             f"{r['control_steps'] / r['loop_seconds']:.0f} | "
             f"{_fmt(r['floor_round_trip_us'] and 1e6 / r['floor_round_trip_us'])} "
             'at the floor |',
             f"| states in the MCAP | {r['states_recorded']} | {r['states_expected']} |",
             f"| commands in the MCAP | {r['commands_recorded']} | {r['commands_expected']} |",
             f"| plant: timeouts, publish retries | {r['plant_counters'].get('timeouts')}, "
             f"{r['plant_counters'].get('publish_retries')} | 0, 0 |",
             'Limits: each control step is one round trip plant -> controller -> plant, plus '
             f"{r['decimation'] - 1} further states per step that the plant publishes and "
             'the recorder (a third Python process) must take; the plant waits for the '
             'recorder only through backpressure. Per control step 8 messages (5 states, '
             '/clock, command, status) go through Fast DDS and Python callbacks, in three '
             'processes on two cores; the replica moves exactly these (and nothing else: no '
             'model, control law or MCAP), the round-trip floor one message each way.']
    if r.get('exit_code'):
        lines.append(f"run_experiment FAILED (exit {r['exit_code']}): {r.get('stderr_tail')}")
    return '\n'.join(lines)


def _replica_note(replica: Optional[dict]) -> str:
    """What the replica run of section 2 received, or why it has no number."""
    if not replica:
        return 'replica not run'
    got = replica['runs'][-1]['received']
    note = ('replica (bare rclpy), mean of the runs before and after the loop: '
            + ' and '.join(f"{_fmt(r['us_per_step'])} us" for r in replica['runs'])
            + f"; its recorder got {got.get('state')} states, {got.get('command')} commands, "
            f"{got.get('status')} statuses, {got.get('clock')} clocks")
    return note + (f"; FAILED: {replica['error']}" if replica.get('error') else '')


@benchmark('lockstep', '2. Lockstep over ROS: the paper case with the recorder', lockstep_table)
def bench_lockstep(opts) -> dict:
    """Section 2: run_experiment --mode lockstep; wall time, messages, ratio to the floor."""
    import tempfile
    from truss_studies.run_log import read_run
    from truss_bench import ros_loop as bench_ros
    from truss_bench.ros_loop import shutdown_counters
    from truss_plant.core.model import decimation
    _ros_environment()
    plant, cfg = _paper_case('fuzzy')
    n_dec = decimation(plant.plant_rate_factor, cfg.control_rate_factor)
    steps = plant.steps_for_periods(opts.periods)
    seconds_per_tau = _paper_parameter('seconds_per_tau', 1.0)
    result = {'case': f'config/paper.yaml, mode fuzzy, {opts.periods:g} forcing periods '
                      f'({steps} plant steps, {steps // n_dec} control steps), lockstep, '
                      'with the recorder',
              'periods': opts.periods, 'states_expected': steps,
              'control_steps': steps // n_dec, 'commands_expected': steps // n_dec,
              'decimation': n_dec, 'seconds_per_tau': seconds_per_tau,
              'simulated_seconds': steps * plant.step_size * seconds_per_tau}
    replica_before = bench_ros.measure_lockstep_replica(steps, n_dec)
    with tempfile.TemporaryDirectory(prefix='bench_lockstep_') as out:
        cmd = [sys.executable, '-m', 'truss_bringup.run_experiment', '--params',
               PAPER_YAML, '--mode', 'lockstep', '--periods', repr(opts.periods),
               '--out', out, '--no-progress']
        t0 = time.perf_counter()
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=3600, cwd=ROOT)
        result['wall_seconds'] = time.perf_counter() - t0
        result['exit_code'] = run.returncode
        result['stderr_tail'] = run.stderr.strip().splitlines()[-5:]
        log = read_run(os.path.join(out, 'run.mcap'))
        with open(os.path.join(out, 'truss_plant.log'), encoding='utf-8',
                  errors='replace') as f:
            lines = [ln.split('shutting down; ', 1)[1] for ln in f if 'shutting down; ' in ln]
        result['plant_counters'] = shutdown_counters(lines[-1]) if lines else {}
    t = log.states['log_time']
    result['states_recorded'], result['commands_recorded'] = log.steps_recorded()
    result['loop_seconds'] = float(t.max() - t.min()) * 1e-9 if len(t) > 1 else math.nan
    result['real_time_factor_loop'] = result['simulated_seconds'] / result['loop_seconds']
    result['real_time_factor_wall'] = result['simulated_seconds'] / result['wall_seconds']
    floor_us, single_us, source = _floor_round_trip_us(opts)
    result['floor_round_trip_us'], result['floor_source'] = floor_us, source
    result['floor_executor'] = NODE_EXECUTOR
    result['floor_seconds'] = floor_us and floor_us * 1e-6 * result['control_steps']
    result['ratio_loop_to_floor'] = (floor_us and result['loop_seconds']
                                     / result['floor_seconds'])
    result['single_threaded_round_trip_us'] = single_us
    result['ratio_loop_to_single_threaded_floor'] = (
        single_us and result['loop_seconds'] / (single_us * 1e-6 * result['control_steps']))
    result['ratio_wall_to_floor'] = (floor_us and result['wall_seconds']
                                     / result['floor_seconds'])
    result['loop_us_per_step'] = result['loop_seconds'] * 1e6 / result['control_steps']
    result['replica'] = bench_ros.bracket_replica(
        [replica_before, bench_ros.measure_lockstep_replica(steps, n_dec)])
    replica_us = result['replica']['us_per_step']
    result['replica_us_per_step'] = replica_us
    result['ratio_loop_to_replica'] = replica_us and result['loop_us_per_step'] / replica_us
    return result


def _paper_parameter(name: str, default):
    """A ``/**`` parameter of config/paper.yaml (``default`` when the file lacks it)."""
    tree = param_files.load_parameter_file(PAPER_YAML if os.path.exists(PAPER_YAML) else None)
    return tree.get('/**', {}).get(name, default)


def realtime_table(r: dict) -> str:
    """Rates and jitter per topic, state-to-command latency, late cycles."""
    lines = [f"case: {r['case']}",
             '| topic | nominal Hz | achieved Hz | period jitter p50 / p99 / max us '
             '(publisher) | p99 at arrival (middleware) | p99 at this probe\'s callback |',
             '|---|---|---|---|---|---|']
    for topic in ('state', 'command'):
        t = r[topic]
        j = t['jitter']
        lines.append(f"| {t['topic']} | {t['nominal_hz']:.0f} | {t['rate_hz']:.1f} | "
                     f"{_fmt(j['p50_us'])} / {_fmt(j['p99_us'])} / {_fmt(j['max_us'])} | "
                     f"{_fmt(t['jitter_received']['p99_us'])} | "
                     f"{_fmt(t['jitter_probe_callback']['p99_us'])} |")
    lat = r['latency']
    lines += [f"state-to-command latency (the plant's write of a state to the arrival here of "
              f"the command computed from it, "
              f"{lat['count']} commands): p50 {_fmt(lat['p50_us'])} us, p99 "
              f"{_fmt(lat['p99_us'])} us, max {_fmt(lat['max_us'])} us; commands whose state "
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


@benchmark('realtime', '3. Realtime over ROS: plant 1 kHz, control 200 Hz', realtime_table)
def bench_realtime(opts) -> dict:
    """Section 3: achieved rates, period jitter, state-to-command latency, late cycles."""
    import tempfile
    from truss_bench.ros_loop import TopicRecorder, shutdown_counters
    from truss_runtime.contract import COMMAND, STATE
    from truss_runtime.processes import NodeProcess
    from truss_plant.core.model import decimation
    _ros_environment()
    plant, cfg = _paper_case('fuzzy')
    seconds_per_tau = 0.001 / plant.step_size            # one plant step = 1 ms
    state_period = plant.step_size * seconds_per_tau
    command_period = state_period * decimation(plant.plant_rate_factor,
                                               cfg.control_rate_factor)
    args = ['--params-file', PAPER_YAML, '-p', 'time_mode:=realtime',
            '-p', f'seconds_per_tau:={seconds_per_tau!r}']
    warmup = 0.5
    result = {'case': f'config/paper.yaml, mode fuzzy, time_mode realtime, seconds_per_tau '
                      f'{seconds_per_tau:.6g} (plant step 1 ms), {opts.duration:g} s window '
                      f'after {warmup:g} s of running',
              'seconds_per_tau': seconds_per_tau, 'duration': opts.duration}
    recorder = TopicRecorder()
    with tempfile.TemporaryDirectory(prefix='bench_realtime_') as logs:
        nodes = [NodeProcess('controller', 'fuzzy_fl_controller', 'controller_node', args,
                             os.path.join(logs, 'controller.log')),
                 NodeProcess('plant', 'truss_plant', 'plant_node',
                             args + ['-p', 'expected_subscribers:=2'],
                             os.path.join(logs, 'plant.log'))]
        t_run = time.perf_counter()
        try:
            for node in nodes:
                node.start()
            if not recorder.ros.spin_for(30.0, lambda: len(recorder.commands) > 0):
                raise RuntimeError('realtime: no command within 30 s:\n'
                                   + nodes[1].log_tail() + nodes[0].log_tail())
            t_start = time.perf_counter_ns() + int(warmup * 1e9)
            t_end = t_start + int(opts.duration * 1e9)
            recorder.ros.spin_for(warmup + opts.duration + 0.2,
                                  lambda: time.perf_counter_ns() > t_end + int(0.1e9))
        finally:
            codes = {node.name: node.stop() for node in reversed(nodes)
                     if node.process is not None}
            result['run_seconds'] = time.perf_counter() - t_run
            recorder.close()
        counters = {node.name: shutdown_counters(node.last_line_with('shutting down; '))
                    for node in nodes}
    result['exit_codes'] = codes
    result['counters'] = counters
    result['late_cycles'] = {name: counters[name].get('late_cycles') for name in counters}
    # columns: callback (perf_counter), step, source (publisher's write), received (middleware)
    states = np.array(recorder.states, dtype=np.int64).reshape(-1, 4)
    commands = np.array(recorder.commands, dtype=np.int64).reshape(-1, 4)
    for key, topic, rows, nominal in (('state', STATE.resolve(), states, state_period),
                                      ('command', COMMAND.resolve(), commands,
                                       command_period)):
        window = rows[(rows[:, 0] >= t_start) & (rows[:, 0] < t_end)]

        def jitter(column, window=window, nominal=nominal):
            return _percentiles_us(np.abs(np.diff(window[:, column]) - nominal * 1e9))
        result[key] = {'topic': topic, 'nominal_hz': 1.0 / nominal,
                       'received': int(len(window)), 'rate_hz': len(window) / opts.duration,
                       'jitter': jitter(2), 'jitter_received': jitter(3),
                       'jitter_probe_callback': jitter(0)}
    in_window = commands[(commands[:, 0] >= t_start) & (commands[:, 0] < t_end)]
    index = np.searchsorted(states[:, 1], in_window[:, 1], side='right') - 1
    matched = ((index >= 0) & (states[np.maximum(index, 0), 1] == in_window[:, 1])
               if len(states) else np.zeros(len(in_window), dtype=bool))
    # the state's write by the plant to the command's arrival, through the controller
    result['latency'] = _percentiles_us(in_window[matched, 3] - states[index[matched], 2])
    result['latency_unmatched'] = int(np.count_nonzero(~matched))
    return result


# ----------------------------------------------------------------- section 4: the core alone


def ivp_closed_loop(plant: PlantConfig, controller: FuzzyFeedbackLinearization,
                    periods: float, method: str, rtol: float, atol: float):
    """The sampled closed loop with scipy.integrate.solve_ivp as the plant integrator.

    Same timing as closed_loop.simulate: u from the state at every control instant, held
    over the control interval, which solve_ivp integrates on its own (the right-hand side
    jumps at the instants), with the samples at the plant steps from its dense output.
    Returns (x, x', force, number of right-hand-side evaluations), samples k = 0 .. N - 1.
    """
    from scipy.integrate import solve_ivp
    n_dec = check_compatible(plant, controller)
    n = plant.steps_for_periods(periods)
    h = plant.step_size
    p = plant.truss

    def rhs(t, y, u):
        """(x', x'') with the model's one right-hand side (model.equation_of_motion)."""
        return y[1], equation_of_motion(excitation(t, p), y[0], y[1], u, p)

    x, v, force = np.empty(n), np.empty(n), np.zeros(n)
    y = np.array(plant.initial_state, dtype=float)
    x[0], v[0] = y
    nfev = 0
    for k0 in range(0, n - 1, n_dec):
        u = controller.compute(float(y[0]), float(y[1])).force
        k1 = min(k0 + n_dec, n - 1)
        sol = solve_ivp(rhs, (k0 * h, k1 * h), y, method=method, rtol=rtol, atol=atol,
                        t_eval=np.arange(k0 + 1, k1 + 1) * h, args=(u,))
        if not sol.success:
            raise RuntimeError(f'solve_ivp {method} failed at tau = {k0 * h:g}: {sol.message}')
        x[k0 + 1:k1 + 1], v[k0 + 1:k1 + 1], force[k0 + 1:k1 + 1] = sol.y[0], sol.y[1], u
        y = sol.y[:, -1].copy()
        nfev += sol.nfev
    return x, v, force, nfev


def _paper_case(mode: str = 'fuzzy'):
    from truss_studies.scenario import load_scenario
    plant, controller, _ = load_scenario(PAPER_YAML if os.path.exists(PAPER_YAML) else None,
                                         [f'fuzzy_fl_controller.mode={mode}'])
    return plant, controller.config


def _ivp_section(opts, plant, cfg) -> dict:
    """solve_ivp at matched accuracy: loosest decade tolerance with error <= the RK4's."""
    ref_method, ref_tol = 'DOP853', 1e-13
    t0 = time.perf_counter()
    ref = ivp_closed_loop(plant, FuzzyFeedbackLinearization(cfg), opts.periods, ref_method,
                          ref_tol, ref_tol * 1e-2)
    ref_seconds = time.perf_counter() - t0

    def error(x, v):
        return float(max(np.max(np.abs(x - ref[0])), np.max(np.abs(v - ref[1]))))

    rk4 = simulate(plant, FuzzyFeedbackLinearization(cfg), opts.periods)
    rk4_error = error(rk4.x, rk4.x_dot)
    fine_plant = PlantConfig(plant.truss, plant.initial_state, 8 * plant.plant_rate_factor)
    fine = simulate(fine_plant, FuzzyFeedbackLinearization(cfg), opts.periods)
    out = {'reference': {'method': ref_method, 'rtol': ref_tol, 'atol': ref_tol * 1e-2,
                         'seconds': ref_seconds,
                         'error_of_rk4_at_h_over_8': error(fine.x[::8], fine.x_dot[::8])},
           'rk4_error': rk4_error,
           'error_measure': "max over the samples k = 0..N-1 of |x - x_ref| and |x' - x_ref'|",
           'methods': {}}
    for method in opts.methods:
        tried = []
        for exponent in range(1, 13):
            tol = 10.0 ** -exponent
            t0 = time.perf_counter()
            x, v, _, nfev = ivp_closed_loop(plant, FuzzyFeedbackLinearization(cfg),
                                            opts.periods, method, tol, tol)
            seconds = time.perf_counter() - t0
            tried.append({'tol': tol, 'error': error(x, v), 'seconds': seconds, 'nfev': nfev})
            if tried[-1]['error'] <= rk4_error:
                break
        match = tried[-1]
        seconds = min(match['seconds'], _best_of(opts.repeat - 1, lambda: ivp_closed_loop(
            plant, FuzzyFeedbackLinearization(cfg), opts.periods, method, match['tol'],
            match['tol']))) if opts.repeat > 1 else match['seconds']
        out['methods'][method] = {'rtol': match['tol'], 'atol': match['tol'],
                                  'error': match['error'], 'matched': match['error'] <= rk4_error,
                                  'nfev': match['nfev'], 'seconds_per_run': seconds,
                                  'runs_per_second': 1.0 / seconds, 'tried': tried}
    return out


def core_table(r: dict) -> str:
    """The runs/s table of section 4 and the note on the solve_ivp tolerances."""
    lines = [f"case: {r['case']}",
             '| engine | scenarios per call | s per call | runs/s | ns per scenario-step |',
             '|---|---|---|---|---|']
    steps = r['steps_per_run']

    def row(name, m, seconds):
        lines.append(f'| {name} | {m} | {seconds:.3g} | {m / seconds:.4g} | '
                     f'{seconds / (m * steps) * 1e9:.3g} |')

    row('scalar core (closed_loop.simulate)', 1, r['scalar']['seconds_per_run'])
    for b in r['batch']:
        row('batch engine (numba kernel), 1 process', b['M'], b['seconds'])
    ref = r.get('compiled_reference')
    if ref and 'ns_per_scenario_step' in ref:
        m = ref['scenarios']
        row(f"C reference peer ({' '.join(ref['flags'])}), 1 core", m,
            ref['ns_per_scenario_step'] * 1e-9 * m * steps)
        lines.append(f"engine / C reference at M = {m}: {ref['engine_over_reference']:.2f} x "
                     f"(same run, target <= 2; |x_final engine - C| of scenario 0: "
                     f"{ref['x_final_difference']:.1g}, -O3 may fuse multiply-adds)")
    elif ref:
        lines.append(f"C reference peer: {ref['error']}")
    jit = r.get('jit')
    if jit:
        lines.append(f"JIT warm-up (first call in a new process, counted in no row above): "
                     f"{jit['cold_seconds']:.1f} s compiling, {jit['cached_seconds']:.1f} s "
                     f"with the on-disk cache (numba import included)")
    ivp = r.get('solve_ivp')
    if ivp:
        for method, m in ivp['methods'].items():
            row(f"solve_ivp {method} rtol=atol={m['rtol']:.0e}", 1, m['seconds_per_run'])
        ref = ivp['reference']
        lines.append(
            f"solve_ivp tolerances: the loosest decade whose trajectory error (max |x - x_ref|,"
            f" |x' - x_ref'| over all samples) is <= the RK4's {ivp['rk4_error']:.2g}; "
            + '; '.join(f"{k}: {m['error']:.2g} at {m['rtol']:.0e} ({m['nfev']} evaluations)"
                        + ('' if m['matched'] else ' NOT MATCHED')
                        for k, m in ivp['methods'].items())
            + f". Reference: {ref['method']} rtol={ref['rtol']:.0e} (agrees with RK4 at h/8 to"
            f" {ref['error_of_rk4_at_h_over_8']:.1g}). Both hold u over each control interval;"
            " solve_ivp restarts at each of them, which, not the tolerance, bounds its step.")
    return '\n'.join(lines)


def _jit_warmup() -> dict:
    """Seconds of a new process's first simulate_batch call: compiling, then from the cache."""
    import tempfile
    code = ('import time; t = time.perf_counter(); from fuzzy_fl_controller.core import batch; '
            'from truss_plant.core.model import PlantConfig; '
            'from fuzzy_fl_controller.core.control_law import ControllerConfig; '
            'p = batch.PlantBatch.from_config(PlantConfig.from_dict({}), size=1); '
            'c = batch.ControllerBatch.from_config(ControllerConfig.from_dict({}), size=1); '
            'batch.simulate_batch(p, c, 0.01); print(time.perf_counter() - t)')
    with tempfile.TemporaryDirectory(prefix='truss_numba_') as cache:
        env = dict(os.environ, TRUSS_NUMBA_CACHE=cache)
        times = [float(subprocess.run([sys.executable, '-c', code], env=env, check=True,
                                      capture_output=True, text=True).stdout)
                 for _ in range(2)]
    return {'cold_seconds': times[0], 'cached_seconds': times[1]}


@benchmark('core', '4. The core alone: paper runs per second', core_table)
def bench_core(opts) -> dict:
    """Section 4: scalar core, batch engine (M = sizes), C reference peer, solve_ivp."""
    from truss_bench.compiled_peer import run_reference
    plant, cfg = _paper_case('fuzzy')
    steps = plant.steps_for_periods(opts.periods)
    result = {'case': f'config/paper.yaml, mode fuzzy, {opts.periods:g} forcing periods '
                      f'({steps} RK4 steps, {steps // 5} control samples)',
              'periods': opts.periods, 'steps_per_run': steps, 'repeat': opts.repeat}
    seconds = _best_of(opts.repeat, lambda: simulate(plant, FuzzyFeedbackLinearization(cfg),
                                                     opts.periods))
    result['scalar'] = {'seconds_per_run': seconds, 'runs_per_second': 1.0 / seconds}
    result['batch'] = []
    batch.simulate_batch(batch.PlantBatch.from_config(plant, size=1),     # JIT warm-up,
                         batch.ControllerBatch.from_config(cfg, size=1), 0.01)  # see 'jit'
    for m in opts.sizes:
        plants = batch.PlantBatch.from_config(plant, size=m)
        ctls = batch.ControllerBatch.from_config(cfg, size=m)
        seconds = _best_of(opts.repeat if m < 10000 else 1,
                           lambda: batch.simulate_batch(plants, ctls, opts.periods))
        result['batch'].append({'M': m, 'seconds': seconds, 'runs_per_second': m / seconds,
                                'ns_per_scenario_step': seconds / (m * steps) * 1e9})
    result['jit'] = _jit_warmup()
    m = max(opts.sizes)
    try:
        ref = run_reference(plant, cfg, opts.periods, m)
        engine = next(b for b in result['batch'] if b['M'] == m)
        plants = batch.PlantBatch.from_config(plant, size=1)
        ctls = batch.ControllerBatch.from_config(cfg, size=1)
        x_final = float(batch.simulate_batch(plants, ctls, opts.periods).metrics['x_final'][0])
        ref.update(engine_ns_per_scenario_step=engine['ns_per_scenario_step'],
                   engine_over_reference=engine['ns_per_scenario_step']
                   / ref['ns_per_scenario_step'],
                   x_final_difference=abs(x_final - ref['x_final_0']))
    except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
        ref = {'error': f'not run: {exc}'}
    result['compiled_reference'] = ref
    if opts.methods:
        result['solve_ivp'] = _ivp_section(opts, plant, cfg)
    return result


# ----------------------------------------------------------------- sweep: the engine on Dask


def _pool_peer(plants, ctls, periods: float, jobs: int) -> float:
    """Seconds of the former home-made pool (processes over equal chunks): a peer only."""
    import concurrent.futures as cf
    edges = np.linspace(0, len(plants), jobs + 1).round().astype(int)
    parts = [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]
    with cf.ProcessPoolExecutor(max_workers=jobs) as pool:
        one = slice(0, 1)
        list(pool.map(batch.simulate_batch, [plants.take(one)] * jobs, [ctls.take(one)] * jobs,
                      [0.01] * jobs))                                      # start + JIT load
        t0 = time.perf_counter()
        list(pool.map(_theorem_run, [plants.take(p) for p in parts],
                      [ctls.take(p) for p in parts], [periods] * jobs))
        return time.perf_counter() - t0


def _theorem_run(plants, ctls, periods: float):
    """What a Monte Carlo task computes: the closed loop with the theorem numbers."""
    return batch.simulate_batch(plants, ctls, periods, theorem=True)


def sweep_table(r: dict) -> str:
    lines = [f"case: {r['case']}", '| engine | seconds | runs/s |', '|---|---|---|']
    for name, key in (('batch engine, 1 process', 'in_process'),
                      (f"process pool peer, {r['workers']} processes", 'pool'),
                      (f"sweep on a Dask LocalCluster of {r['workers']} workers (all in)",
                       'dask')):
        lines.append(f"| {name} | {r[key]['seconds']:.3g} | {r[key]['runs_per_second']:.4g} |")
    lines.append(f"throughput ratio Dask / best in-process: "
                 f"{r['ratio_dask_to_best_in_process']:.3f} (target >= 0.95; the runs alone: "
                 f"the sweep's first task to its last result against the peers' runs, each "
                 f"without its process start and JIT load); all in: {r['ratio_all_in']:.3f} "
                 f"(the sweep's {r['dask']['seconds'] - r['dask']['compute_seconds']:.1f} s "
                 f"outside the runs: cluster start, kernel load, CSV, plots); "
                 f"seconds_10k_40 = {r['seconds_10k_40']:.1f}, all in (target < 25)")
    return '\n'.join(lines)


@benchmark('sweep', '6. Sweeps on Dask: LocalCluster against one process and a pool',
           sweep_table)
def bench_sweep(opts) -> dict:
    """scripts/sweep montecarlo (mode fuzzy, no spread: the paper case --sweep-scenarios
    times) on the default LocalCluster, wall time from the command's start to its files,
    against the same runs (with the theorem numbers, as a Monte Carlo task computes them) in
    one process and on a process pool of as many workers."""
    import tempfile
    from truss_studies.tools import sweep
    plant, cfg = _paper_case('fuzzy')
    m, periods = opts.sweep_scenarios, opts.periods
    workers = os.cpu_count() or 1
    plants = batch.PlantBatch.from_config(plant, size=m)
    ctls = batch.ControllerBatch.from_config(cfg, size=m)
    batch.simulate_batch(plants.take(slice(0, 1)), ctls.take(slice(0, 1)), 0.01)  # JIT
    t0 = time.perf_counter()
    _theorem_run(plants, ctls, periods)
    in_process = time.perf_counter() - t0
    pool = _pool_peer(plants, ctls, periods, workers)
    with tempfile.TemporaryDirectory(prefix='truss_sweep_bench_') as out:
        t0 = time.perf_counter()
        code = sweep.main(['montecarlo', '--params', PAPER_YAML, '--set',
                           'fuzzy_fl_controller.mode=fuzzy', '--modes', 'fuzzy',
                           '--spread', '0', '--scenarios', str(m), '--periods', f'{periods:g}',
                           '--workers', str(workers), '--batch-size', '1000',
                           '--quiet', '--out', out])
        dask_seconds = time.perf_counter() - t0
        if code != 0:
            raise RuntimeError(f'sweep montecarlo exited with {code}')
        with open(os.path.join(out, 'run.json'), encoding='utf-8') as f:
            compute = json.load(f)['compute_seconds']
    best = min(in_process, pool)
    return {'case': f'{m} paper-case runs (mode fuzzy) of {periods:g} periods',
            'scenarios': m, 'periods': periods, 'workers': workers,
            'in_process': {'seconds': in_process, 'runs_per_second': m / in_process},
            'pool': {'seconds': pool, 'runs_per_second': m / pool},
            'dask': {'seconds': dask_seconds, 'runs_per_second': m / dask_seconds,
                     'compute_seconds': compute},
            'ratio_dask_to_best_in_process': best / compute,
            'ratio_all_in': best / dask_seconds,
            'seconds_10k_40': dask_seconds * (10000 / m) * (40 / periods)}


# ----------------------------------------------------------------- soak


def soak_table(r: dict) -> str:
    """Memory of each process at the start and end of the soak run, and the message counts."""
    lines = [f"case: {r['case']}",
             '| process | RSS at 5 % (MiB) | RSS at the end (MiB) | growth (MiB) | '
             'growth per 10^5 states (MiB) | max (MiB) |', '|---|---|---|---|---|---|']
    for name, m in r['memory'].items():
        lines.append(f"| {name} | {_fmt(m['start_mib'], '.1f')} | {_fmt(m['end_mib'], '.1f')} "
                     f"| {_fmt(m['growth_mib'], '+.1f')} | "
                     f"{_fmt(m['growth_per_1e5_states_mib'], '+.2f')} | "
                     f"{_fmt(m['max_mib'], '.1f')} |")
    lines += [f"states recorded: {r['states_recorded']} of {r['states_expected']}, commands "
              f"{r['commands_recorded']} of {r['commands_expected']}; wall "
              f"{r['wall_seconds']:.0f} s ({r['states_expected'] / r['wall_seconds']:.0f} "
              f"states/s); exit codes {r['exit_codes']}",
              'Limits: RSS includes the interpreter, rclpy and Fast DDS (tens of MiB at start); '
              "the recorder's MCAP chunk buffer is bounded by its chunk size and flush period."]
    return '\n'.join(lines)


@benchmark('soak', '5. Soak: 10^6 states through controller and recorder, memory', soak_table)
def bench_soak(opts) -> dict:
    """The lockstep paper case over ``--soak-states`` plant steps; RSS of every process."""
    import tempfile
    from truss_studies.run_log import read_run
    from truss_bench.ros_loop import rss_mib
    from truss_runtime.processes import NodeProcess, stop_run
    from truss_bringup.run_experiment import build_parameter_tree
    from truss_plant.core.model import decimation
    _ros_environment()
    plant, cfg = _paper_case('fuzzy')
    periods = opts.soak_states / (2.0 * plant.plant_rate_factor)
    steps = plant.steps_for_periods(periods)
    n_dec = decimation(plant.plant_rate_factor, cfg.control_rate_factor)
    result = {'case': f'config/paper.yaml, mode fuzzy, lockstep, {periods:g} forcing periods '
                      f'({steps} states, {steps // n_dec} commands), with the recorder',
              'states_expected': steps, 'commands_expected': steps // n_dec}
    with tempfile.TemporaryDirectory(prefix='bench_soak_') as out:
        params = os.path.join(out, 'parameters.yaml')
        with open(params, 'w', encoding='utf-8') as f:
            f.write(param_files.to_parameter_yaml(
                build_parameter_tree(PAPER_YAML, [], 'lockstep', periods)))
        mcap_path = os.path.join(out, 'soak.mcap')
        procs = [NodeProcess('mcap_recorder', 'truss_recording', 'recorder_node',
                             ['-p', f'output:={mcap_path}', '-p', f'last_step:={steps - 1}'],
                             os.path.join(out, 'rec.log')),
                 NodeProcess('fuzzy_fl_controller', 'fuzzy_fl_controller', 'controller_node',
                             ['--params-file', params], os.path.join(out, 'ctl.log')),
                 NodeProcess('truss_plant', 'truss_plant', 'plant_node',
                             ['--params-file', params], os.path.join(out, 'plant.log'))]
        samples = {p.name: [] for p in procs}         # (fraction of the run done, MiB)
        total_tau = steps * plant.step_size
        t0 = time.perf_counter()
        for p in procs:
            p.start()
        try:
            while procs[-1].poll() is None and time.perf_counter() - t0 < 7200:
                time.sleep(1.0)
                text = procs[-1].last_line_with('progress: tau ')
                done = float(text.split()[0]) / total_tau if text else 0.0
                for p in procs:
                    mib = rss_mib(p.process.pid) if p.poll() is None else None
                    if mib is not None:
                        samples[p.name].append((done, mib))
            result['wall_seconds'] = time.perf_counter() - t0
        finally:
            recorder, controller, plant_proc = procs
            result['exit_codes'] = stop_run(plant_proc, controller, recorder, lockstep=True)
        log = read_run(mcap_path)
    result['states_recorded'], result['commands_recorded'] = log.steps_recorded()
    result['memory'] = {}
    for name, rows in samples.items():
        warm = [mib for done, mib in rows if done >= 0.05] or [mib for _, mib in rows]
        start, end = (warm[0], warm[-1]) if warm else (None, None)
        growth = None if start is None else end - start
        result['memory'][name] = {
            'start_mib': start, 'end_mib': end, 'growth_mib': growth,
            'growth_per_1e5_states_mib': None if growth is None else growth * 1e5 / steps,
            'max_mib': max((m for _, m in rows), default=None), 'samples': len(rows)}
    return result


# ----------------------------------------------------------------- command line


def write_results(path: str, machine: dict, sections: Dict[str, dict]) -> None:
    """Merge ``sections`` into the JSON at ``path`` (other sections kept), with the machine."""
    doc = {}
    if os.path.exists(path):
        try:
            with open(path, encoding='utf-8') as f:
                doc = json.load(f)
        except (OSError, ValueError):
            doc = {}
    doc['machine'] = machine
    doc.setdefault('sections', {}).update(sections)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, 'w', encoding='utf-8') as f:
        json.dump(doc, f, indent=2)
        f.write('\n')


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='bench', description=__doc__.split('\n')[0])
    keys = [b.key for b in BENCHMARKS]
    parser.add_argument('--sections', nargs='+', choices=keys, default=keys)
    parser.add_argument('--periods', type=float, default=40.0,
                        help='forcing periods per run (default: 40, the paper case)')
    parser.add_argument('--round-trips', type=int, default=2000,
                        help='middleware: round trips per executor pair (default: 2000)')
    parser.add_argument('--messages', type=int, default=20000,
                        help='middleware: messages per throughput run (default: 20000)')
    parser.add_argument('--duration', type=float, default=10.0,
                        help='realtime: seconds measured (default: 10)')
    parser.add_argument('--soak-states', type=int, default=1_000_000,
                        help='soak: plant steps (= state messages) of the run (default: 10^6)')
    parser.add_argument('--sizes', type=int, nargs='+', default=[1, 100, 1000, 10000],
                        help='scenarios per batch call (default: 1 100 1000 10000)')
    parser.add_argument('--repeat', type=int, default=3, help='best of R (default: 3)')
    parser.add_argument('--sweep-scenarios', type=int, default=10000,
                        help='sweep: paper-case runs per engine (default: 10000)')
    parser.add_argument('--methods', nargs='*', default=['RK45', 'DOP853'],
                        help='solve_ivp methods (default: RK45 DOP853; none to skip)')
    parser.add_argument('--quick', action='store_true',
                        help='smoke run: 2 periods, M up to 100, once, 300 round trips, '
                        '3000 messages, 3 s realtime, a soak of 20000 states')
    parser.add_argument('--out', default=os.path.join(ROOT, 'bench', 'results.json'))
    opts = parser.parse_args(argv)
    if opts.quick:
        opts.periods, opts.repeat = 2.0, 1
        opts.sizes = [m for m in opts.sizes if m <= 100] or [1]
        opts.round_trips, opts.messages = min(opts.round_trips, 300), min(opts.messages, 3000)
        opts.duration = min(opts.duration, 3.0)
        opts.soak_states = min(opts.soak_states, 20000)
        opts.sweep_scenarios = min(opts.sweep_scenarios, 200)
    machine = machine_state()
    print(f"machine: {machine['cpu_count']} x {machine['cpu_model']}, load average "
          + ' '.join(f'{v:.2f}' for v in machine['load_average'])
          + f", Python {machine['python']}, numpy {machine['numpy']}, scipy {machine['scipy']}")
    results = {}
    opts.results = results          # later sections read earlier ones (lockstep: the floor)
    for b in BENCHMARKS:
        if b.key not in opts.sections:
            continue
        print(f'\n## {b.title}', flush=True)
        start = {'timestamp': machine_state()['timestamp'],
                 'load_average_before': list(os.getloadavg())}
        results[b.key] = {**b.run(opts), **start, 'load_average_after': list(os.getloadavg())}
        print(b.table(results[b.key]), flush=True)
    write_results(opts.out, machine, results)
    print(f'\nwrote {opts.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
