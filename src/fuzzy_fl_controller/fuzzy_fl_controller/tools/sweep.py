"""scripts/sweep: parameter sweeps on the vectorized batch engine, over all cores.

    sweep bifurcation [--params FILE] [--set ...] [--gamma-min G0 --gamma-max G1 --points N]
                      [--transient P] [--periods P] [--jobs J] --out DIR
    sweep lyapunov    (the same options)
    sweep montecarlo  [--params FILE] [--set ...] [--scenarios N] [--periods P] [--spread F]
                      [--gamma-spread F] [--xi-spread F] [--modes M ...] [--seed S]
                      [--check N] [--jobs J] --out DIR

bifurcation: the stroboscopic Poincare map x(2 pi n/Omega) of the uncontrolled truss against
gamma (DIR/bifurcation.csv, .png). lyapunov: the largest Lyapunov exponent against gamma
(DIR/lyapunov.csv, .png). montecarlo: N plants with alpha2, alpha3 (and optionally gamma, xi)
drawn uniformly within +-spread of the parameter file's values, the controller's estimates
unchanged, every plant run under each mode (DIR/montecarlo.csv with one row per scenario and
mode, DIR/montecarlo.png with the metric histograms per mode, DIR/summary.json). --check N
reruns N random rows with the scalar core and reports the largest metric deviation.
"""

import argparse
import concurrent.futures as cf
import csv
import json
import math
import multiprocessing
import os
import sys
import time
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from fuzzy_fl_controller import batch
from fuzzy_fl_controller.control_law import MODES
from fuzzy_fl_controller.metrics import METRIC_KEYS
from fuzzy_fl_controller.tools.simulate import add_scenario_arguments, load_scenario
from truss_plant import chaos

CHUNK_MAX = 5000          # scenarios per task: the work arrays stay in a core's L2 cache
_COUNTER = None           # shared progress counter of a worker process (runs completed)


# ----------------------------------------------------------------- parallel chunks


def _init_worker(counter) -> None:
    global _COUNTER
    _COUNTER = counter


class _Reporter:
    """Progress callback (k, n) of one chunk of ``size`` runs, adding run fractions to a sink."""

    def __init__(self, size: int, sink: Callable[[float], None]):
        self.size, self.sink, self.done = size, sink, 0.0

    def __call__(self, k: int, n: int) -> None:
        now = self.size * k / n
        self.sink(now - self.done)
        self.done = now


def _shared_sink(delta: float) -> None:
    with _COUNTER.get_lock():
        _COUNTER.value += delta


def _task(func: Callable, args: tuple, size: int, sink=None):
    """Run ``func(*args, progress=...)`` in a worker, reporting to the shared counter."""
    return func(*args, progress=_Reporter(size, sink or _shared_sink))


def run_chunks(func: Callable, chunks: Sequence[tuple], sizes: Sequence[int], jobs: int,
               desc: str, unit: str = 'run', show: bool = True) -> list:
    """``[func(*chunk, progress=cb) for chunk in chunks]`` on ``jobs`` processes.

    A tqdm bar on stderr counts ``sum(sizes)`` units (a chunk's ``progress(k, n)`` callbacks
    advance it by size k/n); results come back in the order of ``chunks``.
    """
    from tqdm import tqdm
    total = float(sum(sizes))
    fmt = ('{l_bar}{bar}| {n:.0f}/{total:.0f} ' + unit + 's [{elapsed}<{remaining}, '
           '{rate_fmt}]')
    with tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not show,
              bar_format=fmt, dynamic_ncols=True) as bar:
        if jobs <= 1 or len(chunks) == 1:
            return [_task(func, c, s, sink=bar.update) for c, s in zip(chunks, sizes)]
        counter = multiprocessing.Value('d', 0.0)
        with cf.ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker,
                                    initargs=(counter,)) as pool:
            futures = [pool.submit(_task, func, c, s) for c, s in zip(chunks, sizes)]
            pending = set(futures)
            while pending:
                done, pending = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_EXCEPTION)
                bar.update(min(counter.value, total) - bar.n)
                failed = [f for f in done if f.exception() is not None]
                if failed:
                    for f in pending:
                        f.cancel()
                    raise failed[0].exception()
            return [f.result() for f in futures]


def split(total: int, jobs: int, chunk_max: int = CHUNK_MAX) -> List[slice]:
    """Index slices covering range(total): a multiple of ``jobs`` chunks, <= chunk_max each."""
    n = max(1, min(total, jobs * math.ceil(math.ceil(total / chunk_max) / jobs)))
    edges = np.linspace(0, total, n + 1).round().astype(int)
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


# ----------------------------------------------------------------- bifurcation, lyapunov


def _gamma_plants(args) -> batch.PlantBatch:
    plant, _, _ = load_scenario(args.params, args.overrides)
    gammas = np.linspace(args.gamma_min, args.gamma_max, args.points)
    return batch.PlantBatch.from_config(plant, gamma=gammas)


def _gamma_chunks(plants: batch.PlantBatch, jobs: int) -> List[batch.PlantBatch]:
    """Chunks of >= 64 gamma values (below, numpy's per-call overhead dominates anyway)."""
    return [plants.take(p) for p in split(len(plants), min(jobs, max(1, len(plants) // 64)))]


def _run_over_gamma(args, kernel, label: str):
    """(plants, start time, per-chunk results) of ``kernel`` over the gamma grid."""
    plants = _gamma_plants(args)
    t0 = time.perf_counter()
    chunks = _gamma_chunks(plants, args.jobs)
    results = run_chunks(kernel, [(c, args.periods, args.transient) for c in chunks],
                         [len(c) for c in chunks], args.jobs, label, 'gamma', not args.quiet)
    return plants, t0, results


def cmd_bifurcation(args) -> int:
    plants, t0, results = _run_over_gamma(args, chaos.poincare_batch, 'bifurcation')
    xs = np.concatenate([r[0] for r in results])
    vs = np.concatenate([r[1] for r in results])
    wall = time.perf_counter() - t0
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, 'bifurcation.csv'), 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(['gamma', 'period', 'x', 'x_dot'])
        for i, g in enumerate(plants.gamma):
            for n in range(args.periods):
                w.writerow([repr(float(g)), args.transient + n + 1, repr(float(xs[i, n])),
                            repr(float(vs[i, n]))])
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 5))
    ax.plot(np.repeat(plants.gamma, args.periods), xs.ravel(), '.k', ms=1.5, alpha=0.6)
    ax.set_xlabel('gamma (forcing amplitude)')
    ax.set_ylabel('x at tau = 2 pi n / Omega')
    ax.set_title(f'Bifurcation diagram of the uncontrolled truss ({args.periods} periods '
                 f'after {args.transient})')
    _save(fig, os.path.join(args.out, 'bifurcation.png'))
    # distinct stroboscopic values per gamma: 1 = period-1 orbit, many = chaos/quasi-periodic
    distinct = [len(np.unique(np.round(row, 6))) for row in xs]
    print(f'bifurcation: {len(plants)} gamma values in [{args.gamma_min:g}, '
          f'{args.gamma_max:g}], {args.transient} + {args.periods} periods, {wall:.1f} s')
    print(f'  period-1 (one Poincare point): {sum(d == 1 for d in distinct)}; '
          f'>= {args.periods // 2} distinct points: '
          f'{sum(d >= args.periods // 2 for d in distinct)}')
    print(f'  wrote {args.out}/bifurcation.csv, bifurcation.png')
    return 0


def cmd_lyapunov(args) -> int:
    plants, t0, results = _run_over_gamma(args, chaos.largest_lyapunov_batch, 'lyapunov')
    lle = np.concatenate(results)
    wall = time.perf_counter() - t0
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, 'lyapunov.csv'), 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(['gamma', 'lle'])
        for g, v in zip(plants.gamma, lle):
            w.writerow([repr(float(g)), repr(float(v))])
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(plants.gamma, lle, '.-', ms=3)
    ax.axhline(0.0, color='k', lw=0.8)
    ax.set_xlabel('gamma (forcing amplitude)')
    ax.set_ylabel('largest Lyapunov exponent (1/tau)')
    ax.set_title(f'Largest Lyapunov exponent, uncontrolled truss ({args.periods} periods '
                 f'after {args.transient})')
    _save(fig, os.path.join(args.out, 'lyapunov.png'))
    positive = plants.gamma[lle > 0]
    print(f'lyapunov: {len(plants)} gamma values in [{args.gamma_min:g}, {args.gamma_max:g}],'
          f' {args.transient} + {args.periods} periods, {wall:.1f} s')
    print(f'  LLE > 0 (chaotic) at {len(positive)} of them'
          + (f', gamma {positive.min():.4g} .. {positive.max():.4g}' if len(positive) else '')
          + f'; max LLE {np.max(lle):.4g} at gamma = {plants.gamma[np.argmax(lle)]:.4g}')
    print(f'  wrote {args.out}/lyapunov.csv, lyapunov.png')
    return 0


# ----------------------------------------------------------------- monte carlo


def montecarlo_batches(args):
    """(plants, controllers, scenario index, sampled parameters) of every run, mode-major."""
    plant, controller, _ = load_scenario(args.params, args.overrides)
    rng = np.random.default_rng(args.seed)
    n = args.scenarios
    t = plant.truss

    def spread(value, fraction):
        return value * rng.uniform(1.0 - fraction, 1.0 + fraction, n) if fraction \
            else np.full(n, value)

    drawn = {'alpha2': spread(t.alpha2, args.spread), 'alpha3': spread(t.alpha3, args.spread),
             'gamma': spread(t.gamma, args.gamma_spread), 'xi': spread(t.xi, args.xi_spread)}
    k = len(args.modes)
    plants = batch.PlantBatch.from_config(plant, **{p: np.tile(v, k) for p, v in drawn.items()})
    controllers = batch.ControllerBatch.from_config(controller.config,
                                                    mode=np.repeat(args.modes, n))
    return plants, controllers, np.tile(np.arange(n), k), drawn


def _montecarlo_chunk(plants, controllers, periods, progress=None):
    return batch.simulate_batch(plants, controllers, periods, progress=progress).metrics


def _check_one(plants, controllers, periods, progress=None):
    out = batch.scalar_reference(plants, controllers, 0, periods)
    if progress is not None:
        progress(1, 1)
    return out


def cmd_montecarlo(args) -> int:
    for f, name in ((args.spread, '--spread'), (args.gamma_spread, '--gamma-spread'),
                    (args.xi_spread, '--xi-spread')):
        if not 0.0 <= f < 1.0:
            print(f'sweep: error: {name} = {f} must be in [0, 1)', file=sys.stderr)
            return 2
    plants, controllers, scenario_index, drawn = montecarlo_batches(args)
    total = len(plants)
    t0 = time.perf_counter()
    parts = split(total, args.jobs)
    results = run_chunks(_montecarlo_chunk,
                         [(plants.take(p), controllers.take(p), args.periods) for p in parts],
                         [p.stop - p.start for p in parts], args.jobs, 'montecarlo',
                         show=not args.quiet)
    wall = time.perf_counter() - t0
    metrics = {k: np.concatenate([r[k] for r in results]) for k in METRIC_KEYS}
    modes = [MODES[c] for c in controllers.mode]
    os.makedirs(args.out, exist_ok=True)
    columns = ['scenario', 'mode', 'alpha2', 'alpha3', 'gamma', 'xi'] + list(METRIC_KEYS)
    with open(os.path.join(args.out, 'montecarlo.csv'), 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(columns)
        for i in range(total):
            w.writerow([int(scenario_index[i]), modes[i]]
                       + [repr(float(getattr(plants, p)[i]))
                          for p in ('alpha2', 'alpha3', 'gamma', 'xi')]
                       + [int(metrics[k][i]) if k == 'snap_through_count'
                          else repr(float(metrics[k][i])) for k in METRIC_KEYS])
    summary = {'scenarios': args.scenarios, 'periods': args.periods, 'modes': args.modes,
               'runs': total, 'seed': args.seed, 'jobs': args.jobs, 'wall_seconds': wall,
               'runs_per_second': total / wall,
               'spread': {'alpha2': args.spread, 'alpha3': args.spread,
                          'gamma': args.gamma_spread, 'xi': args.xi_spread},
               'per_mode': {}}
    for mode in args.modes:
        sel = np.array([m == mode for m in modes])
        summary['per_mode'][mode] = {
            k: {'median': float(np.median(metrics[k][sel])),
                'p95': float(np.percentile(metrics[k][sel], 95)),
                'max': float(np.max(metrics[k][sel]))}
            for k in ('max_abs_error', 'rms_error', 'rms_force', 'max_abs_force')}
        summary['per_mode'][mode]['runs_with_snap_through'] = int(
            np.count_nonzero(metrics['snap_through_count'][sel]))
    if args.check:
        summary['check'] = check_against_scalar(args, plants, controllers, metrics, modes)
    _histograms(args, metrics, modes)
    with open(os.path.join(args.out, 'summary.json'), 'w', encoding='utf-8') as f:
        json.dump(summary, f, indent=2)
        f.write('\n')
    print(format_summary(summary))
    print(f'  wrote {args.out}/montecarlo.csv, montecarlo.png, summary.json')
    return 0


def check_against_scalar(args, plants, controllers, metrics, modes) -> dict:
    """Rerun ``args.check`` random rows with the scalar core; the largest deviations."""
    rng = np.random.default_rng([args.seed, 1])
    rows = rng.choice(len(plants), size=min(args.check, len(plants)), replace=False)
    refs = run_chunks(_check_one, [(plants.take([i]), controllers.take([i]), args.periods)
                                   for i in rows],
                      [1] * len(rows), args.jobs, 'scalar check', show=not args.quiet)
    dev = {k: max(abs(float(metrics[k][i]) - float(ref[k])) for i, ref in zip(rows, refs))
           for k in METRIC_KEYS}
    return {'rows': [int(i) for i in rows], 'modes': sorted({modes[i] for i in rows}),
            'max_abs_deviation': dev, 'max_abs_deviation_all': max(dev.values())}


def format_summary(s: dict) -> str:
    """The printed summary: runs, speed, one line per mode, the scalar check."""
    lines = [f"montecarlo: {s['scenarios']} scenarios x {len(s['modes'])} modes = {s['runs']} "
             f"runs of {s['periods']:g} periods in {s['wall_seconds']:.1f} s "
             f"({s['runs_per_second']:.0f} runs/s, {s['jobs']} jobs)",
             '| mode | max_abs_error median / p95 / max | rms_error median / p95 | '
             'rms_force median | max_abs_force max | runs with snap-through |',
             '|---|---|---|---|---|---|']
    for mode, m in s['per_mode'].items():
        a, r = m['max_abs_error'], m['rms_error']
        lines.append(f"| {mode} | {a['median']:.3g} / {a['p95']:.3g} / {a['max']:.3g} | "
                     f"{r['median']:.3g} / {r['p95']:.3g} | {m['rms_force']['median']:.3g} | "
                     f"{m['max_abs_force']['max']:.3g} | {m['runs_with_snap_through']} |")
    if 'check' in s:
        c = s['check']
        lines.append(f"scalar check: {len(c['rows'])} runs ({', '.join(c['modes'])}) recomputed "
                     f"with closed_loop.simulate: max |deviation| of the metrics = "
                     f"{c['max_abs_deviation_all']:.3g}")
    return '\n'.join(lines)


def _histograms(args, metrics: Dict[str, np.ndarray], modes: List[str]) -> None:
    plt = _pyplot()
    keys = ('max_abs_error', 'rms_error', 'rms_force', 'max_abs_force')
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    for ax, key in zip(axes.ravel(), keys):
        values = np.abs(metrics[key])
        positive = values[values > 0]
        lo = positive.min() if len(positive) else 1e-12
        hi = max(values.max(), lo * 10)
        bins = np.geomspace(lo, hi, 50)
        for mode in args.modes:
            v = values[np.array([m == mode for m in modes])]
            ax.hist(np.clip(v, lo, hi), bins=bins, histtype='step', lw=1.4, label=mode)
        ax.set_xscale('log')
        ax.set_xlabel(key + (' (last half)' if key != 'x_final' else ''))
        ax.set_ylabel('runs')
        ax.legend(fontsize=8)
    fig.suptitle(f'Monte Carlo: {args.scenarios} plants, alpha2, alpha3 within '
                 f'+-{100 * args.spread:g} %, {args.periods:g} periods')
    fig.tight_layout()
    _save(fig, os.path.join(args.out, 'montecarlo.png'))


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: str) -> None:
    fig.savefig(path, dpi=120)
    import matplotlib.pyplot as plt
    plt.close(fig)


# ----------------------------------------------------------------- command line


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='sweep', description=__doc__.split('\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)

    def common(p):
        add_scenario_arguments(p)
        p.add_argument('--jobs', type=int, default=os.cpu_count() or 1,
                       help='worker processes (default: the number of CPUs)')
        p.add_argument('--out', required=True, metavar='DIR', help='output directory')
        p.add_argument('--quiet', action='store_true', help='no progress bar')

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
    p = sub.add_parser('montecarlo', help='FL vs fuzzy vs adaptive on random plants')
    common(p)
    p.add_argument('--scenarios', type=int, default=1000, help='random plants (default: 1000)')
    p.add_argument('--periods', type=float, default=40.0, help='forcing periods (default: 40)')
    p.add_argument('--spread', type=float, default=0.2,
                   help='alpha2, alpha3 uniform within +-spread of their values (default 0.2)')
    p.add_argument('--gamma-spread', type=float, default=0.0,
                   help='gamma uniform within +-this fraction (default: 0, fixed)')
    p.add_argument('--xi-spread', type=float, default=0.0,
                   help='xi uniform within +-this fraction (default: 0, fixed)')
    p.add_argument('--modes', nargs='+', choices=MODES, default=['fl', 'fuzzy', 'adaptive'])
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--check', type=int, default=0, metavar='N',
                   help='rerun N random runs with the scalar core; report the max deviation')
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error('--jobs must be >= 1')
    for name in ('points', 'periods', 'scenarios'):
        if getattr(args, name, 1) <= 0:
            parser.error(f'--{name} must be > 0')
    if getattr(args, 'transient', 0) < 0:
        parser.error('--transient must be >= 0')
    try:
        return {'bifurcation': cmd_bifurcation, 'lyapunov': cmd_lyapunov,
                'montecarlo': cmd_montecarlo}[args.command](args)
    except ValueError as exc:  # ParameterError and ParameterFileError are ValueErrors
        print(f'sweep: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
