"""scripts/run_experiment: the closed loop over ROS 2, each node its own process.

    run_experiment --params FILE [--set NODE.PARAM=VALUE ...] --mode lockstep|realtime
                   --periods N --out DIR [--plant plant_node|driver_node] [--live [PORT]]

What ``ros2 launch fuzzy_fl_controller experiment.launch.py`` does on a full install, for
machines without ros2launch: it writes the effective parameter file DIR/parameters.yaml,
starts the ``recorder_node`` (writing DIR/run.mcap), the ``controller_node`` and the
``plant_node`` (found through the ament index, as ``ros2 run`` finds them) with
``--ros-args --params-file``, lets the plant simulate N forcing periods (it exits when done,
``shutdown_when_done``, once its subscribers acknowledged its last states; its log shows
the tau covered), stops the other processes with SIGINT at once (``processes.stop_run``: in
lockstep the recorder, then the controller; in realtime the recorder last; the recorder
drains what is still on its way) and exits non-zero, naming the process and, for a node
that took its fault path (exit code 1), the reason, if any of them failed, or, in lockstep,
if a message is missing from the recording.
DIR also gets trajectory.csv and metrics.json computed from the recording (as
scripts/simulate writes them) and one log file per process. ``--plant driver_node`` runs
the driver template with its simulated hardware adapter instead of the exact plant (its
parameters, e.g. ``--set truss_plant.sensor_noise=[0.001,0.002]``, are validated too).
``--live`` also starts the ``live_bridge`` (port 8765, or PORT; 0: a free one), so Foxglove
watches the run (``ws://127.0.0.1:PORT``); the loop never waits for it.
"""

import argparse
import os
import signal
import sys
import time
from typing import List, Optional

from truss_runtime import param_files
from truss_studies.run_log import read_run
from fuzzy_fl_controller.core.metrics import compute_metrics
from truss_runtime.processes import NodeProcess, stop_run
from truss_runtime.provenance import git_revision
from truss_studies.outputs import write_outputs
from truss_studies.scenario import configs_from_tree
from truss_runtime.param_files import add_parameter_arguments
from truss_plant.core.model import decimation
from truss_plant.parameters import DRIVER_NODE_PARAMS, PLANT_NODE_PARAMS
from truss_runtime.spin import raise_keyboard_interrupt

NODES = [  # (process name, package, executable): the launch file mirrors this list
    ('mcap_recorder', 'truss_recording', 'recorder_node'),
    ('fuzzy_fl_controller', 'fuzzy_fl_controller', 'controller_node'),
    ('truss_plant', 'truss_plant', 'plant_node'),
]
LIVE_NODE = ('live_bridge', 'truss_live', 'live_bridge')   # with --live
PLANT_EXECUTABLES = {'plant_node': PLANT_NODE_PARAMS,   # executable: parameters it declares
                     'driver_node': DRIVER_NODE_PARAMS}


def build_parameter_tree(params_file: Optional[str], overrides: List[str], mode: str,
                         periods: float, live: bool = False) -> dict:
    """The parameter file of the run: the user's, the overrides, the mode and the length."""
    readers = 3 if live else 2        # the other two nodes, and the live_bridge with --live
    extra = [f'/**.time_mode={mode}', f'truss_plant.periods={periods!r}',
             'truss_plant.shutdown_when_done=true',            # the plant ends the run
             f'truss_plant.expected_subscribers={readers}',           # controller, recorder
             f'fuzzy_fl_controller.expected_subscribers={readers}']   # plant, recorder
    return param_files.apply_overrides(param_files.load_parameter_file(params_file),
                                    overrides + extra)


def process_failure(process: NodeProcess, code: int) -> str:
    """``'<node> exited with code <code>'``, with the reason of the node's last fault (the
    text after 'FAULT: ' in its log: a faulted lifecycle node exits with code 1)."""
    reason = process.last_line_with('FAULT: ').split('; ')[0]
    return f'{process.name} exited with code {code}' + (f': {reason}' if reason else '')


def run(args) -> int:
    os.makedirs(args.out, exist_ok=True)
    try:
        tree = build_parameter_tree(args.params, args.overrides, args.mode, args.periods,
                                    args.live is not None)
        # validate everything before starting
        plant, controller = configs_from_tree(tree, PLANT_EXECUTABLES[args.plant])
    except ValueError as exc:
        print(f'run_experiment: error: {exc}', file=sys.stderr)
        return 2
    params_path = os.path.join(args.out, 'parameters.yaml')
    with open(params_path, 'w', encoding='utf-8') as f:
        f.write(param_files.to_parameter_yaml(tree))
    n_steps = plant.steps_for_periods(args.periods)
    mcap_path = os.path.join(args.out, 'run.mcap')
    if os.path.exists(mcap_path):
        print(f'run_experiment: error: {mcap_path} exists; choose a new --out',
              file=sys.stderr)
        return 2
    run_metadata = (('time_mode', args.mode), ('periods', args.periods),
                    ('git_revision', git_revision()))
    recorder_args = ['-p', f'output:={mcap_path}', '-p', f'run_parameters_file:={params_path}',
                     '-p', f'last_step:={n_steps - 1}',
                     '-p', 'run_metadata:=[' + ','.join(f"'{k}={v}'" for k, v in run_metadata)
                     + ']']
    executables = {name: exe for name, _, exe in NODES + [LIVE_NODE]}
    executables['truss_plant'] = args.plant
    ros_args = {'mcap_recorder': recorder_args, 'live_bridge': ['-p', f'port:={args.live}']}
    try:
        processes = [NodeProcess(name, pkg, executables[name],
                                 ros_args.get(name, ['--params-file', params_path]),
                                 os.path.join(args.out, f'{name}.log'))
                     for name, pkg, _ in ([LIVE_NODE] if args.live is not None else []) + NODES]
    except FileNotFoundError as exc:
        print(f'run_experiment: error: {exc}', file=sys.stderr)
        return 2
    signal.signal(signal.SIGINT, raise_keyboard_interrupt)   # Ctrl-C and SIGTERM end the
    signal.signal(signal.SIGTERM, raise_keyboard_interrupt)  # run as ros2 launch does
    plant_process = processes[-1]
    failures = []
    shown = live_shown = ''
    start = time.monotonic()
    try:
        for p in processes:
            p.start()
        while plant_process.poll() is None:    # the plant exits once the periods are simulated
            time.sleep(0.1)
            dead = [p for p in processes[:-1] if p.poll() is not None]
            if dead:
                failures += [process_failure(p, p.poll()).replace(' exited ', ' exited early ')
                             for p in dead]
                break
            if time.monotonic() - start > args.timeout:
                failures.append(f'timed out after {args.timeout:g} s')
                break
            if args.live is not None and not live_shown:
                live_shown = processes[0].last_line_with('live view on ').split(' ')[0]
                if live_shown:
                    print(f'\rlive view: {live_shown} (Foxglove: Open connection, Foxglove '
                          'WebSocket)', file=sys.stderr, flush=True)
            if args.progress and plant_process.last_line_with('progress: ') != shown:
                shown = plant_process.last_line_with('progress: ')
                print(f'\r{args.mode}: {shown}', end='', file=sys.stderr, flush=True)
        if plant_process.poll() not in (None, 0):
            failures.append(process_failure(plant_process, plant_process.poll()))
    except KeyboardInterrupt:
        failures.append('interrupted')
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):    # stopping escalates by itself
            signal.signal(sig, signal.SIG_IGN)
        if args.progress:
            print(file=sys.stderr)
        *live, recorder_proc, controller_proc, _ = processes
        codes = stop_run(plant_process, controller_proc, recorder_proc,
                         args.mode == 'lockstep', live)
        by_name = {p.name: p for p in processes}
        for name, code in codes.items():                # in the order they stopped
            if code != 0 and not any(f.startswith(name) for f in failures):
                failures.append(process_failure(by_name[name], code))

    if os.path.exists(mcap_path):
        log = read_run(mcap_path)
        traj = log.trajectory()
        if len(traj.x):
            metrics = compute_metrics(traj.x, traj.force, controller.config.x_desired[0])
            write_outputs(args.out, traj, metrics, param_files.to_parameter_yaml(tree))
        n_states, n_commands = log.steps_recorded()
        print(f'{n_states} states, {n_commands} commands recorded in '
              f'{time.monotonic() - start:.1f} s: {mcap_path}')
        expected_commands = n_steps // decimation(plant.plant_rate_factor,
                                                  controller.config.control_rate_factor)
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


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='run_experiment', description=__doc__.split('\n')[0])
    add_parameter_arguments(parser)
    parser.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep',
                        help='time mode of the run (sets /**.time_mode)')
    parser.add_argument('--periods', type=float, required=True,
                        help='forcing periods 2 pi/Omega to run')
    parser.add_argument('--out', required=True, metavar='DIR', help='output directory')
    parser.add_argument('--plant', choices=sorted(PLANT_EXECUTABLES), default='plant_node',
                        help='plant-side executable of truss_plant (default: plant_node; '
                        'driver_node: the driver template with simulated hardware)')
    parser.add_argument('--live', nargs='?', type=int, const=8765, metavar='PORT',
                        help='also start the live_bridge for Foxglove on PORT (default 8765; '
                        '0: a free port)')
    parser.add_argument('--no-progress', dest='progress', action='store_false',
                        help='do not show the tau covered while running')
    parser.add_argument('--timeout', type=float, default=3600.0,
                        help='give up after this many wall seconds (default 3600)')
    return run(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
