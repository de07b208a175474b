"""scripts/bench: benchmarks against the floor; writes bench/results.json and prints tables.

    bench [--sections KEY ...] [--periods P] [--round-trips N] [--messages M] [--duration S]
          [--soak-states N] [--sizes M ...] [--repeat R] [--sweep-scenarios N]
          [--law-scenarios N] [--methods RK45 DOP853 ...] [--ceiling-rates HZ ...]
          [--ceiling-duration S] [--hogs N] [--quick] [--out FILE]

The sections (:mod:`truss_bench.sections`; one module each):

* ``middleware`` (section 1, :mod:`truss_bench.middleware`): round trip between two
  processes with the project's messages, per executor pair; no-loss throughput.
* ``lockstep`` (section 2, :mod:`truss_bench.lockstep`): ``run_experiment --mode lockstep``
  of the paper case with the recorder, against a bare-rclpy replica of its message pattern
  and section 1's floor.
* ``realtime`` (section 3, :mod:`truss_bench.realtime`): plant at 1 kHz, control at 200 Hz:
  rates, period jitter, state-to-command latency, late cycles.
* ``core`` (section 4, :mod:`truss_bench.core`): paper runs per second of the scalar core,
  the batch engine at M = 1 ... 100,000 beside the fair compiled C peer (every scenario
  checked bit for bit), the peer's earlier build, the structure-of-arrays floor, solve_ivp.
* ``sweep`` (section 6, :mod:`truss_bench.sweep`): ``scripts/sweep montecarlo`` on a Dask
  LocalCluster against one process and a process pool.
* ``soak`` (section 5, :mod:`truss_bench.soak`): 10^6 states through plant, controller and
  recorder, the memory of each process.
* ``laws`` (section 7, :mod:`truss_bench.laws`): every registered control law in the batch
  engine, ns per scenario-step through the compiled kernel and through the per-scenario
  fallback of a law without a kernel branch, and how much slower the fallback is.
* ``ceiling`` (section 8, :mod:`truss_bench.ceiling`): the realtime loop with the recorder at
  159 Hz to 8 kHz state rate, quiet and beside CPU hogs, figures from the recording; the
  highest rate held.
"""

import argparse
import sys
from typing import List, Optional

from truss_bench.sections import KEYS, BenchOptions, run_bench


def parse_options(argv: Optional[List[str]] = None) -> BenchOptions:
    """Return the bench options of the command line ``argv``."""
    defaults = BenchOptions()
    parser = argparse.ArgumentParser(prog='bench', description=__doc__.split('\n')[0])
    parser.add_argument('--sections', nargs='+', choices=KEYS, default=list(KEYS))
    parser.add_argument('--periods', type=float, default=defaults.periods,
                        help='forcing periods per run (default: 40, the paper case)')
    parser.add_argument('--round-trips', type=int, default=defaults.round_trips,
                        help='middleware: round trips per executor pair (default: 2000)')
    parser.add_argument('--messages', type=int, default=defaults.messages,
                        help='middleware: messages per throughput run (default: 20000)')
    parser.add_argument('--duration', type=float, default=defaults.duration,
                        help='realtime: seconds measured (default: 10)')
    parser.add_argument('--soak-states', type=int, default=defaults.soak_states,
                        help='soak: plant steps (= state messages) of the run (default: 10^6)')
    parser.add_argument('--sizes', type=int, nargs='+', default=list(defaults.sizes),
                        help='core: scenarios per batch call (default: 1 10 100 1000 10000 '
                        '100000)')
    parser.add_argument('--repeat', type=int, default=defaults.repeat,
                        help='best of R (default: 3)')
    parser.add_argument('--sweep-scenarios', type=int, default=defaults.sweep_scenarios,
                        help='sweep: paper-case runs per engine (default: 10000)')
    parser.add_argument('--law-scenarios', type=int, default=defaults.law_scenarios,
                        help='laws: scenarios per kernel call (default: 1000)')
    parser.add_argument('--methods', nargs='*', default=list(defaults.methods),
                        help='solve_ivp methods (default: RK45 DOP853; none to skip)')
    parser.add_argument('--ceiling-rates', type=float, nargs='+',
                        default=list(defaults.ceiling_rates),
                        help='ceiling: state rates in Hz (default: 159.155 1000 2000 4000 8000)')
    parser.add_argument('--ceiling-duration', type=float, default=defaults.ceiling_duration,
                        help='ceiling: seconds per run (default: 5)')
    parser.add_argument('--hogs', type=int, default=defaults.hogs,
                        help='ceiling: CPU hogs beside the loaded runs (default: 2; 0: quiet '
                        'only)')
    parser.add_argument('--quick', action='store_true',
                        help='smoke run: 2 periods, M up to 100, once, 300 round trips, '
                        '3000 messages, 3 s realtime, a soak of 20000 states, 100 scenarios '
                        'per law, the ceiling at 1 kHz for 1 s quiet')
    parser.add_argument('--out', default=defaults.out)
    args = parser.parse_args(argv)
    options = BenchOptions(
        sections=tuple(args.sections), periods=args.periods, round_trips=args.round_trips,
        messages=args.messages, duration=args.duration, soak_states=args.soak_states,
        sizes=tuple(args.sizes), repeat=args.repeat, sweep_scenarios=args.sweep_scenarios,
        law_scenarios=args.law_scenarios, methods=tuple(args.methods),
        ceiling_rates=tuple(args.ceiling_rates), ceiling_duration=args.ceiling_duration,
        hogs=args.hogs, out=args.out)
    return options.quick() if args.quick else options


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of ``bench`` (``scripts/bench``): run the sections asked for."""
    run_bench(parse_options(argv), lambda text: print(text, flush=True))
    return 0


if __name__ == '__main__':
    sys.exit(main())
