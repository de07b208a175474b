"""scripts/run_experiment: the closed loop over ROS 2, each node its own process.

    run_experiment --params FILE [--set NODE.PARAM=VALUE ...] --mode lockstep|realtime
                   --periods N --out DIR

What ``ros2 launch fuzzy_fl_controller experiment.launch.py`` does on a full install, for
machines without ros2launch: it writes the effective parameter file DIR/parameters.yaml,
starts the ``recorder_node`` (writing DIR/run.mcap), the ``controller_node`` and the
``plant_node`` (found through the ament index, as ``ros2 run`` finds them) with
``--ros-args --params-file``, follows ``/clock`` until the run has covered N forcing
periods, stops every process with SIGINT (the recorder last) and exits non-zero, naming the
process, if any of them failed, or, in lockstep, if a message is missing from the recording.
DIR also gets trajectory.csv and metrics.json computed from the recording (as
scripts/simulate writes them) and one log file per process.
"""

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from typing import List, Optional

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from fuzzy_fl_controller import scenario
from fuzzy_fl_controller.log_reader import read_run
from fuzzy_fl_controller.metrics import compute_metrics
from fuzzy_fl_controller.tools.processes import NodeProcess
from fuzzy_fl_controller.tools.simulate import (add_scenario_arguments, configs_from_tree,
                                                write_outputs)
from truss_plant.model import decimation
from truss_plant.ros_interface import CLOCK_QOS, CLOCK_TOPIC, raise_keyboard_interrupt

NODES = [  # (process name, package, executable): the launch file mirrors this list
    ('mcap_recorder', 'fuzzy_fl_controller', 'recorder_node'),
    ('fuzzy_fl_controller', 'fuzzy_fl_controller', 'controller_node'),
    ('truss_plant', 'truss_plant', 'plant_node'),
]


class ClockWatcher(Node):
    """Follows /clock, the plant's simulation time, to see how far the run has come."""

    def __init__(self):
        super().__init__('experiment_clock_watcher')
        self.ns = -1
        self.create_subscription(Clock, CLOCK_TOPIC, self._on_clock, CLOCK_QOS)

    def _on_clock(self, msg: Clock) -> None:
        self.ns = max(self.ns, msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)


def git_revision() -> str:
    """The project's git revision (with '-dirty' for uncommitted changes), or 'unknown'."""
    root = os.environ.get('TRUSS_FUZZY_FL_ROOT', os.getcwd())
    try:
        rev = subprocess.run(['git', '-C', root, 'describe', '--always', '--dirty',
                              '--abbrev=12'], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return 'unknown'
    return rev.stdout.strip() if rev.returncode == 0 else 'unknown'


def build_parameter_tree(params_file: Optional[str], overrides: List[str], mode: str,
                         periods: float) -> dict:
    """The parameter file of the run: the user's, the overrides, the mode and the length."""
    extra = [f'/**.time_mode={mode}', f'truss_plant.periods={periods!r}',
             'truss_plant.expected_subscribers=2',            # the controller, the recorder
             'fuzzy_fl_controller.expected_subscribers=2']    # the plant, the recorder
    return scenario.apply_overrides(scenario.load_parameter_file(params_file),
                                    overrides + extra)


def run(args) -> int:
    os.makedirs(args.out, exist_ok=True)
    try:
        tree = build_parameter_tree(args.params, args.overrides, args.mode, args.periods)
        plant, controller = configs_from_tree(tree)   # validate everything before starting
    except ValueError as exc:
        print(f'run_experiment: error: {exc}', file=sys.stderr)
        return 2
    params_path = os.path.join(args.out, 'parameters.yaml')
    with open(params_path, 'w', encoding='utf-8') as f:
        f.write(scenario.to_parameter_yaml(tree))
    n_steps = plant.steps_for_periods(args.periods)
    mcap_path = os.path.join(args.out, 'run.mcap')
    if os.path.exists(mcap_path):
        print(f'run_experiment: error: {mcap_path} exists; choose a new --out',
              file=sys.stderr)
        return 2
    recorder_args = ['-p', f'output:={mcap_path}', '-p', f'run_parameters_file:={params_path}',
                     '-p', 'run_metadata:=[' + ','.join(
                         f"'{k}={v}'" for k, v in (('time_mode', args.mode),
                                                  ('periods', args.periods),
                                                  ('git_revision', git_revision()))) + ']']
    try:
        processes = [NodeProcess(name, pkg, exe, recorder_args if name == 'mcap_recorder'
                                 else ['--params-file', params_path],
                                 os.path.join(args.out, f'{name}.log'))
                     for name, pkg, exe in NODES]
    except FileNotFoundError as exc:
        print(f'run_experiment: error: {exc}', file=sys.stderr)
        return 2
    # /clock ticks at control instants: the run is complete at the last one before N
    n_dec = decimation(plant.plant_rate_factor, controller.config.control_rate_factor)
    last_sample_ns = int(round((n_steps - n_dec) * plant.step_size
                               * tree_value(tree, 'seconds_per_tau', 1.0) * 1e9))

    # Ctrl-C and SIGTERM end the run as ros2 launch does: every process gets SIGINT
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, raise_keyboard_interrupt)
    signal.signal(signal.SIGTERM, raise_keyboard_interrupt)
    watcher = ClockWatcher()
    executor = SingleThreadedExecutor()
    executor.add_node(watcher)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    failures = []
    start = time.monotonic()
    try:
        for p in processes:
            p.start()
        while watcher.ns < last_sample_ns - 1000:
            time.sleep(0.1)
            dead = [p for p in processes if p.poll() is not None]
            if dead:
                failures += [f'{p.name} exited early with code {p.poll()}' for p in dead]
                break
            if time.monotonic() - start > args.timeout:
                failures.append(f'timed out after {args.timeout:g} s at simulation time '
                                f'{max(watcher.ns, 0) / 1e9:g} s')
                break
            if args.progress:
                frac = max(watcher.ns, 0) / max(last_sample_ns, 1)
                print(f'\r{args.mode}: tau {frac * n_steps * plant.step_size:8.1f} / '
                      f'{n_steps * plant.step_size:.1f}', end='', file=sys.stderr, flush=True)
        time.sleep(0.3)     # let the last messages reach the recorder
    except KeyboardInterrupt:
        failures.append('interrupted')
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):    # stopping escalates by itself
            signal.signal(sig, signal.SIG_IGN)
        if args.progress:
            print(file=sys.stderr)
        for p in reversed(processes):          # the recorder last, after the loop is quiet
            if p.process is not None:
                code = p.stop()
                if code != 0 and not any(f.startswith(p.name) for f in failures):
                    failures.append(f'{p.name} exited with code {code}')
        executor.shutdown()
        spinner.join(5.0)
        watcher.destroy_node()
        rclpy.try_shutdown()

    if os.path.exists(mcap_path):
        log = read_run(mcap_path)
        traj = log.trajectory()
        if len(traj.x):
            metrics = compute_metrics(traj.x, traj.force, controller.config.x_desired[0])
            write_outputs(args.out, traj, metrics, scenario.to_parameter_yaml(tree))
        n_states, n_commands = len(traj.x), len(log.commands['step'])
        print(f'{n_states} states, {n_commands} commands recorded in '
              f'{time.monotonic() - start:.1f} s: {mcap_path}')
        expected_commands = n_steps // n_dec
        if args.mode == 'lockstep' and not failures and (
                n_states != n_steps or n_commands != expected_commands):
            failures.append(f'messages lost: {n_states} of {n_steps} states, {n_commands} of '
                            f'{expected_commands} commands recorded')
    elif not failures:
        failures.append(f'no recording at {mcap_path}')
    for f in failures:
        print(f'run_experiment: FAILED: {f}', file=sys.stderr)
        for p in processes:
            if f.startswith(p.name):
                print(f'--- last lines of {p.log_path}:\n{p.log_tail()}', file=sys.stderr)
    return 1 if failures else 0


def tree_value(tree: dict, name: str, default):
    """A timing parameter as both nodes see it (the plant's entry wins over /**)."""
    return scenario.node_parameters(tree, scenario.PLANT_NODE).get(name, default)


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='run_experiment', description=__doc__.split('\n')[0])
    add_scenario_arguments(parser)
    parser.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep',
                        help='time mode of the run (sets /**.time_mode)')
    parser.add_argument('--periods', type=float, required=True,
                        help='forcing periods 2 pi/Omega to run')
    parser.add_argument('--out', required=True, metavar='DIR', help='output directory')
    parser.add_argument('--no-progress', dest='progress', action='store_false',
                        help='do not show the tau covered while running')
    parser.add_argument('--timeout', type=float, default=3600.0,
                        help='give up after this many wall seconds (default 3600)')
    return run(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
