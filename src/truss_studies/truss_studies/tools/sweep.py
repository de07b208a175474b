"""scripts/sweep: parameter sweeps on the compiled batch engine, on a Dask cluster.

    sweep bifurcation [--params FILE] [--set ...] [--gamma-min G0 --gamma-max G1 --points N]
                      [--transient P] [--periods P] [CLUSTER] --out DIR
    sweep lyapunov    (the same options)
    sweep montecarlo  [--params FILE] [--set ...] [--scenarios N] [--periods P] [--spread F]
                      [--gamma-spread F] [--xi-spread F] [--modes M ...] [--seed S]
                      [--check N] [CLUSTER] --out DIR
    CLUSTER: [--workers N | --scheduler ADDRESS] [--batch-size B] [--resume] [--quiet]

bifurcation: the stroboscopic Poincare map x(2 pi n/Omega) of the uncontrolled truss against
gamma (DIR/bifurcation.csv, .png). lyapunov: the largest Lyapunov exponent against gamma
(DIR/lyapunov.csv, .png). montecarlo: N plants with alpha2, alpha3 (and optionally gamma, xi)
drawn uniformly within +-spread of the parameter file's values, the controller's estimates
unchanged, every plant run under each mode (DIR/montecarlo.csv with one row per scenario and
mode, DIR/montecarlo.png with the metric histograms per mode, DIR/summary.json). --check N
reruns N random rows with the scalar core and reports the largest metric deviation.

The work goes to Dask in batches (--batch-size scenarios per task): a LocalCluster of
--workers processes on 127.0.0.1 by default, or the cluster of --scheduler ADDRESS (or of
DASK_SCHEDULER_ADDRESS). Each finished batch is written to DIR/batches/ as it arrives;
--resume computes only the batches missing there. The random parameters of Monte Carlo block
j (RANDOM_BLOCK scenarios) come from the j-th child of SeedSequence(seed).spawn, so the
results are bit-identical for any number of workers, batch size and cluster. Run timings go
to DIR/run.json (the result files hold results only).
"""

import argparse
import sys
from typing import List, Optional

from truss_runtime.param_files import add_parameter_arguments
from truss_studies.scenario import add_modes_argument
from truss_studies.sweep import (
    GAMMA_BATCH,
    RANDOM_BLOCK,
    GammaSweep,
    MonteCarloStudy,
    SchedulerUnreachable,
    run_sweep,
)
from truss_studies.tools.cluster_options import add_cluster_arguments, check_cluster_arguments


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='sweep', description=__doc__.split('\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)

    def common(p):
        add_parameter_arguments(p)
        add_cluster_arguments(p, f'items per task (Monte Carlo: scenarios, rounded up to a '
                              f'multiple of {RANDOM_BLOCK}, default {10 * RANDOM_BLOCK}; gamma '
                              f'sweeps: gamma values, default {GAMMA_BATCH})')

    for name, doc, periods in (('bifurcation', 'Poincare x against gamma', 30),
                               ('lyapunov', 'largest Lyapunov exponent against gamma', 50)):
        p = sub.add_parser(name, help=doc)
        common(p)
        p.add_argument('--gamma-min', type=float, default=0.0)
        p.add_argument('--gamma-max', type=float, default=0.1)
        p.add_argument('--points', type=int, default=201, help='gamma values (default: 201)')
        p.add_argument('--transient', type=int, default=50 if name == 'bifurcation' else 10,
                       help='forcing periods discarded first')
        p.add_argument('--periods', type=int, default=periods,
                       help=f'forcing periods recorded (default: {periods})')
        if name == 'lyapunov':
            p.add_argument('--xi-points', type=int, default=0, metavar='Q',
                           help='a Lyapunov map over gamma x Q damping values (default: '
                           '0, gamma only)')
            p.add_argument('--xi-min', type=float, default=GammaSweep.xi_min)
            p.add_argument('--xi-max', type=float, default=GammaSweep.xi_max)
    p = sub.add_parser('montecarlo', help='FL vs fuzzy vs adaptive on random plants')
    common(p)
    p.add_argument('--scenarios', type=int, default=MonteCarloStudy.scenarios,
                   help=f'random plants (default: {MonteCarloStudy.scenarios})')
    p.add_argument('--periods', type=float, default=MonteCarloStudy.periods,
                   help=f'forcing periods (default: {MonteCarloStudy.periods:g})')
    p.add_argument('--spread', type=float, default=MonteCarloStudy.spread,
                   help='alpha2, alpha3 uniform within +-spread of their values '
                   f'(default {MonteCarloStudy.spread:g})')
    p.add_argument('--gamma-spread', type=float, default=MonteCarloStudy.gamma_spread,
                   help='gamma uniform within +-this fraction (default: 0, fixed)')
    p.add_argument('--xi-spread', type=float, default=MonteCarloStudy.xi_spread,
                   help='xi uniform within +-this fraction (default: 0, fixed)')
    add_modes_argument(p, MonteCarloStudy.modes)
    p.add_argument('--seed', type=int, default=MonteCarloStudy.seed)
    p.add_argument('--check', type=int, default=MonteCarloStudy.check, metavar='N',
                   help='rerun N random runs with the scalar core; report the max deviation')
    args = parser.parse_args(argv)
    check_cluster_arguments(parser, args)
    for name in ('points', 'periods', 'scenarios'):
        if getattr(args, name, 1) <= 0:
            parser.error(f'--{name} must be > 0')
    if getattr(args, 'transient', 0) < 0:
        parser.error('--transient must be >= 0')
    try:
        summary = run_sweep(args.command, vars(args))
    except (SchedulerUnreachable, ValueError) as exc:  # Parameter(File)Error, PluginError
        print(f'sweep: error: {exc}', file=sys.stderr)
        return 2
    print(summary)
    return 0


if __name__ == '__main__':
    sys.exit(main())
