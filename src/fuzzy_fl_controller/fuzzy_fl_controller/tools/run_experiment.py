"""scripts/run_experiment: the closed loop over ROS 2, each node its own process.

    run_experiment --params FILE [--set NODE.PARAM=VALUE ...] --mode lockstep|realtime
                   --periods N --out DIR

What ``ros2 launch fuzzy_fl_controller experiment.launch.py`` does on a full install, for
machines without ros2launch: it writes the effective parameter file DIR/parameters.yaml,
starts ``truss_plant/plant_node`` and ``fuzzy_fl_controller/controller_node`` (found through
the ament index, as ``ros2 run`` finds them) with ``--ros-args --params-file``, observes
``/truss/state`` until the run has covered N forcing periods, stops every process with SIGINT
and exits non-zero, naming the process, if any of them failed. DIR gets trajectory.csv and
metrics.json (as scripts/simulate writes them) and one log file per process.
"""

import argparse
import math
import os
import signal
import sys
import threading
import time
from typing import List, Optional

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from truss_msgs.msg import TrussState

from fuzzy_fl_controller import scenario
from fuzzy_fl_controller.closed_loop import Trajectory
from fuzzy_fl_controller.metrics import compute_metrics
from fuzzy_fl_controller.tools.processes import NodeProcess
from fuzzy_fl_controller.tools.simulate import (add_scenario_arguments, configs_from_tree,
                                                write_outputs)
from truss_plant.ros_interface import LOOP_QOS, STATE_TOPIC, raise_keyboard_interrupt

NODES = [  # (process name, package, executable): the launch file mirrors this list
    ('truss_plant', 'truss_plant', 'plant_node'),
    ('fuzzy_fl_controller', 'fuzzy_fl_controller', 'controller_node'),
]


class StateObserver(Node):
    """Collects every state sample the plant publishes."""

    def __init__(self):
        super().__init__('experiment_observer')
        self.samples = {}
        self.create_subscription(TrussState, STATE_TOPIC, self._on_state, LOOP_QOS)

    def _on_state(self, msg: TrussState) -> None:
        self.samples[msg.step] = (msg.tau, msg.x, msg.x_dot, msg.force)

    def last_step(self) -> int:
        return max(self.samples) if self.samples else -1

    def trajectory(self, n_steps: int) -> Trajectory:
        steps = sorted(s for s in self.samples if s < n_steps)
        rows = np.array([self.samples[s] for s in steps]).reshape(-1, 4)
        return Trajectory(rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3],
                          np.full(len(steps), math.nan))


def build_parameter_tree(params_file: Optional[str], overrides: List[str], mode: str,
                         periods: float) -> dict:
    """The parameter file of the run: the user's, the overrides, the mode and the length."""
    extra = [f'/**.time_mode={mode}', f'truss_plant.periods={periods!r}',
             'truss_plant.expected_subscribers=2']   # the controller and the observer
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
    try:
        processes = [NodeProcess(name, pkg, exe, ['--params-file', params_path],
                                 os.path.join(args.out, f'{name}.log'))
                     for name, pkg, exe in NODES]
    except FileNotFoundError as exc:
        print(f'run_experiment: error: {exc}', file=sys.stderr)
        return 2

    # Ctrl-C and SIGTERM end the run as ros2 launch does: every process gets SIGINT
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, raise_keyboard_interrupt)
    signal.signal(signal.SIGTERM, raise_keyboard_interrupt)
    observer = StateObserver()
    executor = SingleThreadedExecutor()
    executor.add_node(observer)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    failures = []
    start = time.monotonic()
    try:
        for p in processes:
            p.start()
        while observer.last_step() < n_steps - 1:
            time.sleep(0.1)
            dead = [p for p in processes if p.poll() is not None]
            if dead:
                failures += [f'{p.name} exited early with code {p.poll()}' for p in dead]
                break
            if time.monotonic() - start > args.timeout:
                failures.append(f'timed out after {args.timeout:g} s at step '
                                f'{observer.last_step()} of {n_steps}')
                break
            if args.progress:
                tau = max(observer.last_step(), 0) * plant.step_size
                print(f'\r{args.mode}: tau {tau:8.1f} / {n_steps * plant.step_size:.1f}',
                      end='', file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        failures.append('interrupted')
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):    # stopping escalates by itself
            signal.signal(sig, signal.SIG_IGN)
        if args.progress:
            print(file=sys.stderr)
        for p in processes:
            if p.process is not None:
                code = p.stop()
                if code != 0 and not any(f.startswith(p.name) for f in failures):
                    failures.append(f'{p.name} exited with code {code}')
        executor.shutdown()
        spinner.join(5.0)
        traj = observer.trajectory(n_steps)
        observer.destroy_node()
        rclpy.try_shutdown()

    missing = n_steps - len(traj.x)
    if len(traj.x):
        metrics = compute_metrics(traj.x, traj.force, controller.config.x_desired[0])
        write_outputs(args.out, traj, metrics, scenario.to_parameter_yaml(tree))
        print(f'{len(traj.x)} of {n_steps} states observed in '
              f'{time.monotonic() - start:.1f} s; outputs in {args.out}')
    if args.mode == 'lockstep' and missing and not failures:
        failures.append(f'{missing} state messages missing')
    for f in failures:
        print(f'run_experiment: FAILED: {f}', file=sys.stderr)
        for p in processes:
            if f.startswith(p.name):
                print(f'--- last lines of {p.log_path}:\n{p.log_tail()}', file=sys.stderr)
    return 1 if failures else 0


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
