"""The paper comparison offline: the same case under every control mode, one metrics table.

    compare [--params FILE] [--set NODE.PARAM=VALUE ...] [--periods N] [--modes M ...]
            [--out DIR]

Runs the closed loop offline once per mode (the parameters plus ``fuzzy_fl_controller.mode``)
and prints the Markdown table of their metrics; with ``--out``, also writes each run into
DIR/<mode>/ as scripts/simulate does. Exit 0, or 2 when the parameters or a control-law
plugin cannot be used.
"""

import argparse
import os
import sys
import time
from typing import Dict, List, Optional

from fuzzy_fl_controller.core.closed_loop import simulate
from fuzzy_fl_controller.core.metrics import METRIC_KEYS, compute_metrics
from truss_runtime.param_files import add_parameter_arguments
from truss_studies.outputs import write_outputs
from truss_studies.scenario import add_modes_argument, effective_parameters, load_scenario


def format_table(rows: Dict[str, dict]) -> str:
    """Return a Markdown table: one row per mode, one column per metric.

    The max_abs_error of a run that diverged reads ``inf (diverged at tau T)``.
    """
    lines = ['| mode | ' + ' | '.join(METRIC_KEYS) + ' |',
             '|---|' + '---|' * len(METRIC_KEYS)]
    for mode, m in rows.items():
        cells = [str(m[k]) if isinstance(m[k], int) else f'{m[k]:.4g}' for k in METRIC_KEYS]
        if m.get('diverged'):
            cells[METRIC_KEYS.index('max_abs_error')] += \
                f" (diverged at tau {m['diverged_tau']:.4g})"
        lines.append(f'| {mode} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='compare', description=__doc__.split('\n')[0])
    add_parameter_arguments(parser)
    parser.add_argument('--periods', type=float, default=40.0,
                        help='forcing periods per run (default: 40, the paper case)')
    add_modes_argument(parser)
    parser.add_argument('--out', metavar='DIR',
                        help='also write each run (simulate outputs) into DIR/<mode>/')
    args = parser.parse_args(argv)
    rows = {}
    for mode in args.modes:
        overrides = args.overrides + [f"fuzzy_fl_controller.mode='{mode}'"]
        try:
            plant, controller, _ = load_scenario(args.params, overrides)
            start = time.perf_counter()
            traj = simulate(plant, controller, args.periods)
        except ValueError as exc:
            print(f'compare: error: {exc}', file=sys.stderr)
            return 2
        rows[mode] = compute_metrics(traj.x, traj.force, controller.config.x_desired[0],
                                     traj.diverged_tau)
        print(f'{mode:>8}: {args.periods:g} periods (tau 0 .. {traj.tau[-1]:.1f}) in '
              f'{time.perf_counter() - start:.2f} s', file=sys.stderr)
        if args.out:
            write_outputs(os.path.join(args.out, mode), traj, rows[mode],
                          effective_parameters(plant, controller))
    print(format_table(rows))
    return 0


if __name__ == '__main__':
    sys.exit(main())
