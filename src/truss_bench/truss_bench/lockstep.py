"""Section 2, lockstep over ROS: the paper case with the recorder, against two floors.

``run_experiment --mode lockstep`` of the paper case with the recorder (``periods``, 40:
80,000 states, 16,000 control steps): wall time, real-time factor, messages in the MCAP;
the loop time per control step over that of a bare-rclpy replica of the same message
pattern (:mod:`truss_bench.roles`: 5 states and /clock, command and status per step through
three processes with the nodes' QoS, messages and executor; the mean of a run before and
one after the loop; ``ratio_loop_to_replica``), and over section 1's floor (the nodes'
executor's median round trip x control steps; from this run, else from the results file).
The plant's counters come from its status file in the run's directory.
"""

from dataclasses import dataclass
import math
import os
import subprocess
import sys
import tempfile
import time
from typing import Optional

from truss_bench.common import (
    NODE_EXECUTOR,
    PAPER_YAML,
    ROOT,
    fmt,
    paper_case,
    paper_parameter,
    ros_environment,
)
from truss_bench.machine import read_results
from truss_bench.role_processes import bracket_replica, measure_lockstep_replica
from truss_bringup.tools.run_experiment import command
from truss_plant.core.model import decimation
from truss_runtime.processes import status_path_for
from truss_runtime.status import read_status

KEY = 'lockstep'
TITLE = '2. Lockstep over ROS: the paper case with the recorder'


@dataclass(frozen=True)
class Floor:
    """Section 1's median round trips in us (None: not measured) and where they are from."""

    round_trip_us: Optional[float] = None
    single_threaded_us: Optional[float] = None
    source: str = 'section 1 not run'


@dataclass(frozen=True)
class Options:
    """The run of section 2: forcing periods, and section 1's floor to compare with."""

    periods: float = 40.0
    floor: Floor = Floor()


def find_floor(this_run: Optional[dict], results_path: str) -> Floor:
    """Return section 1's floor: from this run's result, else from the results file.

    A result of an earlier run counts only if it measured the nodes' executor.
    """
    if this_run and this_run.get('floor_median_us'):
        return Floor(this_run['floor_median_us'], this_run.get('single_threaded_median_us'),
                     'section 1 of this run')
    earlier = read_results(results_path).get('sections', {}).get('middleware', {})
    if earlier.get('floor_executor') == NODE_EXECUTOR and 'floor_median_us' in earlier:
        return Floor(earlier['floor_median_us'], earlier.get('single_threaded_median_us'),
                     f"section 1 of an earlier run ({earlier.get('timestamp')})")
    return Floor()


def run(opts: Options) -> dict:
    """Run run_experiment --mode lockstep; wall time, messages, ratios to the floors."""
    from truss_studies.run_log import read_run
    ros_environment()
    plant, cfg = paper_case('fuzzy')
    n_dec = decimation(plant.plant_rate_factor, cfg.control_rate_factor)
    steps = plant.steps_for_periods(opts.periods)
    seconds_per_tau = paper_parameter('seconds_per_tau', 1.0)
    result = {'case': f'config/paper.yaml, mode fuzzy, {opts.periods:g} forcing periods '
                      f'({steps} plant steps, {steps // n_dec} control steps), lockstep, '
                      'with the recorder',
              'periods': opts.periods, 'states_expected': steps,
              'control_steps': steps // n_dec, 'commands_expected': steps // n_dec,
              'decimation': n_dec, 'seconds_per_tau': seconds_per_tau,
              'simulated_seconds': steps * plant.step_size * seconds_per_tau}
    replica_before = measure_lockstep_replica(steps, n_dec)
    with tempfile.TemporaryDirectory(prefix='bench_lockstep_') as out:
        cmd = [sys.executable, '-m', 'truss_bringup.tools.run_experiment',
               *command(out, opts.periods, PAPER_YAML, mode='lockstep', progress=False)]
        t0 = time.perf_counter()
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=3600, cwd=ROOT)
        result['wall_seconds'] = time.perf_counter() - t0
        result['exit_code'] = run.returncode
        result['stderr_tail'] = run.stderr.strip().splitlines()[-5:]
        log = read_run(os.path.join(out, 'run.mcap'))
        plant_status = read_status(status_path_for(os.path.join(out, 'truss_plant.log')))
        result['plant_counters'] = plant_status.get('counters', {})
    t = log.states['log_time']
    result['states_recorded'], result['commands_recorded'] = log.steps_recorded()
    result['loop_seconds'] = float(t.max() - t.min()) * 1e-9 if len(t) > 1 else math.nan
    result['real_time_factor_loop'] = result['simulated_seconds'] / result['loop_seconds']
    result['real_time_factor_wall'] = result['simulated_seconds'] / result['wall_seconds']
    floor = opts.floor
    floor_us, single_us = floor.round_trip_us, floor.single_threaded_us
    result['floor_round_trip_us'], result['floor_source'] = floor_us, floor.source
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
    result['replica'] = bracket_replica(
        [replica_before, measure_lockstep_replica(steps, n_dec)])
    replica_us = result['replica']['us_per_step']
    result['replica_us_per_step'] = replica_us
    result['ratio_loop_to_replica'] = replica_us and result['loop_us_per_step'] / replica_us
    return result


def replica_note(replica: Optional[dict]) -> str:
    """Return what the replica runs of section 2 received, or why there is no number."""
    if not replica:
        return 'replica not run'
    got = replica['runs'][-1]['received']
    note = ('replica (bare rclpy), mean of the runs before and after the loop: '
            + ' and '.join(f"{fmt(r['us_per_step'])} us" for r in replica['runs'])
            + f"; its recorder got {got.get('state')} states, {got.get('command')} commands, "
            f"{got.get('status')} statuses, {got.get('clock')} clocks")
    return note + (f"; FAILED: {replica['error']}" if replica.get('error') else '')


def table(r: dict) -> str:
    """Return wall time, real-time factor, message counts and the ratios to the floors."""
    ratio = r['ratio_loop_to_floor']
    lines = [f"case: {r['case']}",
             '| quantity | value | floor / expected |', '|---|---|---|',
             f"| wall time, whole run_experiment (start-up, discovery, shutdown, reading) | "
             f"{r['wall_seconds']:.2f} s | |",
             f"| loop time (first to last state received by the recorder) | "
             f"{r['loop_seconds']:.2f} s | {fmt(r['floor_seconds'], '.2f')} s = "
             f"{r['control_steps']} control steps x {fmt(r['floor_round_trip_us'])} us |",
             f"| loop time per control step / replica's (target <= 1.25) | "
             f"{fmt(r.get('ratio_loop_to_replica'), '.2f')} | "
             f"{fmt(r.get('loop_us_per_step'))} us / {fmt(r.get('replica_us_per_step'))} "
             f"us: {replica_note(r.get('replica'))} |",
             f"| loop time / floor (target <= 1.5) | {fmt(ratio, '.2f')} | "
             f"floor: {r['floor_executor']} round trip, from {r['floor_source']} |",
             f"| loop time / SingleThreadedExecutor floor | "
             f"{fmt(r.get('ratio_loop_to_single_threaded_floor'), '.2f')} | "
             f"{fmt(r.get('single_threaded_round_trip_us'))} us per round trip |",
             f"| real-time factor (simulated {r['simulated_seconds']:.1f} s / loop time) | "
             f"{r['real_time_factor_loop']:.1f} | whole run: {r['real_time_factor_wall']:.1f} |",
             f"| control steps per second of loop time | "
             f"{r['control_steps'] / r['loop_seconds']:.0f} | "
             f"{fmt(r['floor_round_trip_us'] and 1e6 / r['floor_round_trip_us'])} "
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
