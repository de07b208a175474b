"""scripts/compare-laws: the control laws compared on one set of random scenarios.

    compare_laws [--params FILE] [--set ...] [--laws L ...] [--scenarios N] [--levels F ...]
                 [--gamma-range LO HI] [--x0-range LO HI] [--periods P] [--seed S]
                 [--match-rtol R] [--pareto-scenarios N] [--pareto-points K]
                 [--pareto-level F] [CLUSTER] --out DIR
    CLUSTER: [--workers N | --scheduler ADDRESS] [--batch-size B] [--resume] [--quiet]

N scenarios drawn once: the plant's alpha2, alpha3 uniform within +-F of the controller's
estimates (each of --levels; the controller keeps the estimates), gamma uniform in
--gamma-range, x(0) uniform in --x0-range with x'(0) = 0, the parameter file's other values.
Every law runs every scenario with its own defaults and with its main gain matched to FL's
rms force on the paper case (a scan and bisection on log gain to a relative --match-rtol);
then a Pareto sweep of each law's main gain (K gains, on the first --pareto-scenarios
scenarios at the level --pareto-level). Writes DIR/compare_laws.md, compare_laws.csv, summary.json
(the matched gains and their search traces), pareto.png, robustness.png and run.json
(docs/studies.md). The work goes to Dask in batches of --batch-size scenarios (default
250), as for ``sweep``; the results are the same bits for any workers and batch size.
"""

import argparse
import sys
from typing import List, Optional

from truss_runtime.param_files import add_parameter_arguments
from truss_studies.sweep import CompareLawsStudy, SchedulerUnreachable, run_sweep
from truss_studies.sweep.comparison import COMPARE_BATCH, check_study
from truss_studies.sweep.law_gains import MAIN_GAINS, check_registered
from truss_studies.sweep.options import from_options
from truss_studies.tools.cluster_options import add_cluster_arguments, check_cluster_arguments

PROG = 'compare_laws'


def main(argv: Optional[List[str]] = None) -> int:
    d = CompareLawsStudy
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split('\n')[0])
    add_parameter_arguments(parser)
    parser.add_argument('--laws', nargs='+', default=[], metavar='LAW',
                        help='registered laws to compare (default: those of '
                        f"{', '.join(MAIN_GAINS)} that are registered)")
    parser.add_argument('--scenarios', type=int, default=d.scenarios,
                        help=f'random scenarios (default: {d.scenarios})')
    parser.add_argument('--levels', type=float, nargs='+', default=list(d.levels),
                        metavar='F', help='alpha2, alpha3 within +-F of the estimates, one '
                        'pass per F (default: 0.2 0.4)')
    parser.add_argument('--gamma-range', type=float, nargs=2, default=list(d.gamma_range),
                        metavar=('LO', 'HI'), help='gamma uniform in [LO, HI] (default: '
                        f'{d.gamma_range[0]:g} {d.gamma_range[1]:g})')
    parser.add_argument('--x0-range', type=float, nargs=2, default=list(d.x0_range),
                        metavar=('LO', 'HI'), help="x(0) uniform in [LO, HI], x'(0) = 0 "
                        f'(default: {d.x0_range[0]:g} {d.x0_range[1]:g}: both wells)')
    parser.add_argument('--periods', type=float, default=d.periods,
                        help=f'forcing periods per run (default: {d.periods:g})')
    parser.add_argument('--seed', type=int, default=d.seed)
    parser.add_argument('--match-rtol', type=float, default=d.match_rtol, metavar='R',
                        help='matched rms force within a relative R of the budget '
                        f'(default: {d.match_rtol:g})')
    parser.add_argument('--pareto-scenarios', type=int, default=d.pareto_scenarios,
                        metavar='N', help=f'scenarios per Pareto point (default: '
                        f'{d.pareto_scenarios})')
    parser.add_argument('--pareto-points', type=int, default=d.pareto_points, metavar='K',
                        help='main-gain values per law, log-spaced over its range, besides '
                        f'its default and matched gains (default: {d.pareto_points}; 0: no '
                        'Pareto sweep)')
    parser.add_argument('--pareto-level', type=float, default=d.pareto_level, metavar='F',
                        help=f'the level of the Pareto sweep (default: {d.pareto_level:g})')
    add_cluster_arguments(parser, f'scenarios per task (default: {COMPARE_BATCH}); Pareto '
                          'points per task: B / --pareto-scenarios, at least one')
    args = parser.parse_args(argv)
    check_cluster_arguments(parser, args)
    try:
        check_registered(args.laws)
        check_study(from_options(CompareLawsStudy, vars(args)))
        summary = run_sweep('compare_laws', vars(args))
    except (SchedulerUnreachable, ValueError) as exc:  # ParameterError, ParameterFileError
        print(f'{PROG}: error: {exc}', file=sys.stderr)
        return 2
    print(summary)
    return 0


if __name__ == '__main__':
    sys.exit(main())
