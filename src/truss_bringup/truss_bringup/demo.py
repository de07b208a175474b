"""scripts/demo: the main job. The paper case over ROS 2 in lockstep, every mode recorded.

    demo [--params FILE] [--set NODE.PARAM=VALUE ...] [--periods N] [--modes M ...]
         [--no-hardware] [--runs-dir DIR] [--live [PORT]]

For each mode (``--modes``; by default every registered law: off, fl, fuzzy, adaptive, smc,
pid, fuzzy_smc and any plugin's) runs the experiment of scripts/run_experiment in lockstep
(:func:`truss_bringup.run_experiment.run_experiment`: plant, controller and recorder, each
its own process) into a new ``runs/<timestamp>/<mode>/``;
then, unless ``--no-hardware``, the fuzzy controller once more against ``driver_node``
with the simulated hardware of ``HARDWARE`` (noisy, quantized sensing and a lagging
actuator) into ``runs/<timestamp>/fuzzy_hw/``; then scripts/analyze over all recordings
into ``runs/<timestamp>/analysis/``. Prints the comparison table and the paths. ``--live``
starts the live_bridge with each run (run_experiment ``--live``): Foxglove, connected to
``ws://127.0.0.1:8765``, reconnects to each run in turn.
"""

import argparse
import json
import os
import subprocess
import sys
import time
from typing import List, Optional

from truss_bringup.run_experiment import run_experiment
from truss_runtime.param_files import add_parameter_arguments
from truss_studies.scenario import add_modes_argument
from truss_studies.tools.compare import format_table

ROOT = os.environ.get('TRUSS_FUZZY_FL_ROOT', os.getcwd())

# the simulated hardware of the fuzzy_hw run (driver_node's adapter parameters)
HARDWARE = ['truss_plant.sensor_noise=[0.001, 0.002]', 'truss_plant.noise_seed=1',
            'truss_plant.sensor_resolution=[0.0001, 0.0]',
            'truss_plant.actuator_time_constant=0.01']


def new_run_dir(base: str) -> str:
    """Create and return a fresh directory ``base/<timestamp>``.

    A suffix ``-2``, ``-3``, ... tells apart two demos started in the same second.
    """
    stamp = time.strftime('%Y%m%d-%H%M%S')
    path, n = os.path.join(base, stamp), 1
    while os.path.exists(path):
        n += 1
        path = os.path.join(base, f'{stamp}-{n}')
    os.makedirs(path)
    return path


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='demo', description=__doc__.split('\n')[0])
    add_parameter_arguments(parser)
    parser.add_argument('--periods', type=float, default=40.0,
                        help='forcing periods per run (default: 40, the paper case)')
    add_modes_argument(parser)
    parser.add_argument('--no-hardware', dest='hardware', action='store_false',
                        help='skip the fuzzy run against driver_node with simulated hardware')
    parser.add_argument('--runs-dir', default=os.path.join(ROOT, 'runs'),
                        help='where the timestamped run directory goes (default: runs/)')
    parser.add_argument('--live', nargs='?', type=int, const=8765, metavar='PORT',
                        help='watch the runs in Foxglove: start the live_bridge on PORT '
                        '(default 8765)')
    args = parser.parse_args(argv)
    params = args.params or os.path.join(ROOT, 'config', 'paper.yaml')
    run_dir = new_run_dir(args.runs_dir)
    runs = [(mode, mode, 'plant_node', []) for mode in args.modes]
    if args.hardware and 'fuzzy' in args.modes:
        runs.append(('fuzzy_hw', 'fuzzy', 'driver_node', HARDWARE))
    print(f'demo: {len(runs)} runs of {args.periods:g} periods into {run_dir}',
          file=sys.stderr)
    rows, recordings = {}, []
    for name, mode, plant, hardware in runs:
        out = os.path.join(run_dir, name)
        overrides = [f"fuzzy_fl_controller.mode='{mode}'", *hardware, *args.overrides]
        if run_experiment(out, args.periods, params, overrides, 'lockstep', plant,
                          args.live) != 0:
            print(f'demo: the {name} run failed; see {out}/*.log', file=sys.stderr)
            return 1
        with open(os.path.join(out, 'metrics.json'), encoding='utf-8') as f:
            rows[name] = json.load(f)
        recordings.append(os.path.join(out, 'run.mcap'))
    analysis = os.path.join(run_dir, 'analysis')
    result = subprocess.run([sys.executable, '-m', 'truss_studies.tools.analyze',
                             *recordings, '--out', analysis], stdout=subprocess.DEVNULL)
    if result.returncode != 0:
        print('demo: the analysis failed', file=sys.stderr)
        return 1
    print(format_table(rows))
    print(f'\nrecordings: {", ".join(os.path.relpath(r) for r in recordings)}')
    print(f'analysis:   {os.path.relpath(os.path.join(analysis, "index.md"))}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
