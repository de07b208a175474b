"""Parameter sweeps on the compiled batch engine (:mod:`fuzzy_fl_controller.core.batch`), on a
Dask cluster; ``scripts/sweep`` is the command.

:func:`bifurcation`: the stroboscopic Poincare map x(2 pi n/Omega) of the uncontrolled truss
against gamma. :func:`lyapunov`: the largest Lyapunov exponent against gamma (or over gamma x
xi, a Lyapunov map). :func:`montecarlo`: random plants (alpha2, alpha3 and optionally gamma,
xi drawn uniformly around the parameter file's values, :func:`draw_scenarios`) under each
control mode, with the metrics, Theorem 1 and its Corollary over the plants
(:func:`theorem_summary`) and optionally a check of random rows against the scalar core
(:func:`check_against_scalar`). Each takes where it runs and writes (:class:`SweepSetup`)
and what it computes (:class:`GammaSweep`, :class:`MonteCarloStudy`), writes its CSV, figures
and DIR/run.json and returns the summary the command prints.

The work goes to Dask in batches (:class:`Cluster`, :func:`run_batches`): each finished batch
is written to DIR/batches/ as it arrives, and a resumed sweep computes only the batches
missing there. The random parameters of Monte Carlo block j (RANDOM_BLOCK scenarios) come
from the j-th child of SeedSequence(seed).spawn, so the results are bit-identical for any
number of workers, batch size and cluster. No rclpy.
"""

import csv
import hashlib
import json
import math
import os
import pickle
import resource
import sys
import time
from dataclasses import dataclass, replace
from typing import Callable, Dict, Iterator, List, Optional, Sequence

import numpy as np

from fuzzy_fl_controller.core import batch
from fuzzy_fl_controller.core.control_law import MODES, ControllerConfig
from fuzzy_fl_controller.core.metrics import METRIC_KEYS, THEOREM_KEYS
from truss_studies.scenario import load_scenario
from truss_plant.core import chaos
from truss_plant.core.model import PlantConfig

RANDOM_BLOCK = 1000        # Monte Carlo scenarios per random stream (SeedSequence child)
GAMMA_BATCH = 64           # gamma values per task of bifurcation / lyapunov
COMPUTE_SECONDS: Dict[str, float] = {}   # first submit to last result, per sweep name


class SchedulerUnreachable(RuntimeError):
    """The Dask scheduler at the given address did not answer."""


@dataclass(frozen=True)
class SweepSetup:
    """Where a sweep runs and what it writes (the options every ``scripts/sweep`` command
    shares; the defaults are the command line's)."""

    out: str                                # output directory DIR
    params: Optional[str] = None            # parameter YAML (None: the paper case)
    overrides: Sequence[str] = ()           # NODE.PARAM=VALUE, as --set
    workers: Optional[int] = None           # LocalCluster processes on 127.0.0.1 (None: CPUs)
    scheduler: Optional[str] = None         # a Dask scheduler's address instead
    connect_timeout: float = 10.0           # s the scheduler gets to answer
    batch_size: Optional[int] = None        # items per task (None: the sweep's default)
    resume: bool = False                    # compute only the batches missing in DIR/batches
    quiet: bool = False                     # no progress bar, no cluster line


@dataclass(frozen=True)
class GammaSweep:
    """The grid and horizon of :func:`bifurcation` and :func:`lyapunov`: ``points`` gamma
    values in [gamma_min, gamma_max] (times ``xi_points`` xi values in [xi_min, xi_max]: a
    Lyapunov map), ``transient`` forcing periods discarded, then ``periods`` recorded."""

    gamma_min: float
    gamma_max: float
    points: int
    transient: int
    periods: int
    xi_points: int = 0
    xi_min: float = 0.01
    xi_max: float = 0.1


@dataclass(frozen=True)
class MonteCarloStudy:
    """What :func:`montecarlo` draws and runs: ``scenarios`` plants with alpha2, alpha3
    within +-``spread`` (gamma, xi within their own spreads, 0: fixed) of the parameter
    file's values, ``periods`` forcing periods under each of ``modes``, random streams from
    ``seed``; ``check`` random runs recomputed with the scalar core."""

    scenarios: int = 1000
    periods: float = 40.0
    spread: float = 0.2
    gamma_spread: float = 0.0
    xi_spread: float = 0.0
    modes: Sequence[str] = ('fl', 'fuzzy', 'adaptive')
    seed: int = 0
    check: int = 0


# ----------------------------------------------------------------- the cluster


class Cluster:
    """A Dask client: on a LocalCluster (127.0.0.1) or on the scheduler at ``address``.

    LocalCluster: ``workers`` processes of one thread each (the engine is single-threaded
    numba code; one process per core), each with memory_limit = system memory / workers.
    """

    def __init__(self, workers: Optional[int] = None, address: Optional[str] = None,
                 connect_timeout: str = '10s'):
        from distributed import Client, LocalCluster
        self.cluster = None
        self.address = address
        if address:
            try:
                self.client = Client(address, timeout=connect_timeout)
            except (OSError, TimeoutError) as exc:
                raise SchedulerUnreachable(
                    f'cannot reach the Dask scheduler at {address} '
                    f'(within {connect_timeout}): {exc}') from None
        else:
            self.cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1,
                                        threads_per_worker=1, processes=True,
                                        host='127.0.0.1', dashboard_address='127.0.0.1:0',
                                        memory_limit='auto')
            self.client = Client(self.cluster)
        self.client.run(batch.load_kernel)          # compile or load the kernel everywhere

    @property
    def dashboard(self) -> Optional[str]:
        """The dashboard's address, if the scheduler serves one."""
        try:
            return self.client.dashboard_link
        except Exception:          # no dashboard (dask scheduler --no-dashboard)
            return None

    def describe(self) -> str:
        workers = self.client.scheduler_info().get('workers', {})
        where = self.address or f'LocalCluster {self.client.scheduler.address}'
        return (f'dask: {where}, {len(workers)} workers'
                + (f', dashboard {self.dashboard}' if self.dashboard else ''))

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def __enter__(self) -> 'Cluster':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def batches(total: int, size: int, unit: int = 1) -> List[slice]:
    """Index slices covering range(total), ``size`` each (rounded up to a multiple of unit)."""
    size = max(unit, unit * math.ceil(size / unit))
    return [slice(a, min(a + size, total)) for a in range(0, total, size)]


def _batch_path(out: str, name: str, part: slice) -> str:
    return os.path.join(out, 'batches', f'{name}-{part.start:09d}-{part.stop:09d}.npy')


def _save_atomic(path: str, array: np.ndarray) -> None:
    tmp = path + '.part'
    with open(tmp, 'wb') as f:
        np.save(f, array, allow_pickle=False)
    os.replace(tmp, path)


def run_batches(cluster: Cluster, func: Callable, args: tuple, parts: Sequence[slice],
                out: str, name: str, resume: bool, show: bool, unit: str) -> List[str]:
    """``func(*args, part) -> array`` for every part on the cluster, each saved as it arrives.

    Returns the batch files in the order of ``parts``. With ``resume``, parts whose file
    exists are not computed again (DIR/batches/NAME.sweep, a hash of ``args``, must match:
    batches of a sweep with other parameters are refused). A tqdm bar on stderr counts the
    items of the finished batches (distributed.as_completed); a lost worker's batches are
    rescheduled by Dask.
    """
    from distributed import as_completed
    from tqdm import tqdm
    os.makedirs(os.path.join(out, 'batches'), exist_ok=True)
    paths = [_batch_path(out, name, p) for p in parts]
    stamp = os.path.join(out, 'batches', f'{name}.sweep')
    fingerprint = hashlib.sha256(pickle.dumps((func.__name__, args), protocol=4)).hexdigest()
    if resume and os.path.exists(stamp):
        with open(stamp, encoding='utf-8') as f:
            if f.read().strip() != fingerprint:
                raise ValueError(f'--resume: {out}/batches holds the batches of another '
                                 f'{name} sweep (other parameters); use a new --out')
    if not resume:
        for path in paths:
            if os.path.exists(path):
                os.remove(path)
    with open(stamp, 'w', encoding='utf-8') as f:
        f.write(fingerprint + '\n')
    todo = [(p, path) for p, path in zip(parts, paths) if not os.path.exists(path)]
    total = sum(p.stop - p.start for p in parts)
    done = total - sum(p.stop - p.start for p, _ in todo)
    with tqdm(total=total, initial=done, desc=name, unit=unit, file=sys.stderr,
              disable=not show, dynamic_ncols=True) as bar:
        if not todo:
            return paths
        t0 = time.perf_counter()
        futures = {cluster.client.submit(func, *args, p, key=f'{name}-{p.start}-{p.stop}',
                                         pure=False): (p, path) for p, path in todo}
        for future in as_completed(futures):
            part, path = futures.pop(future)
            _save_atomic(path, future.result())
            future.release()
            bar.update(part.stop - part.start)
    COMPUTE_SECONDS[name] = time.perf_counter() - t0
    return paths


# ----------------------------------------------------------------- bifurcation, lyapunov


def _grid(sweep: GammaSweep) -> Dict[str, np.ndarray]:
    """The parameter grid: gamma values, or gamma x xi (gamma-major) for a Lyapunov map."""
    gammas = np.linspace(sweep.gamma_min, sweep.gamma_max, sweep.points)
    if sweep.xi_points:
        xis = np.linspace(sweep.xi_min, sweep.xi_max, sweep.xi_points)
        return {'gamma': np.repeat(gammas, len(xis)), 'xi': np.tile(xis, len(gammas))}
    return {'gamma': gammas}


def _plants(plant: PlantConfig, grid: Dict[str, np.ndarray], part: slice):
    return batch.PlantBatch.from_config(plant, **{k: v[part] for k, v in grid.items()})


def _poincare_task(plant: PlantConfig, grid: Dict[str, np.ndarray], periods: int,
                   transient: int, part: slice) -> np.ndarray:
    return np.stack(chaos.poincare_batch(_plants(plant, grid, part), periods, transient))


def _lyapunov_task(plant: PlantConfig, grid: Dict[str, np.ndarray], periods: int,
                   transient: int, part: slice) -> np.ndarray:
    return chaos.largest_lyapunov_batch(_plants(plant, grid, part), periods, transient)


def _run_over_gamma(setup: SweepSetup, sweep: GammaSweep, task, label: str):
    """(grid, wall seconds, per-batch results in grid order) of ``task`` on the cluster."""
    plant, _, _ = load_scenario(setup.params, setup.overrides)
    grid = _grid(sweep)
    _plants(plant, grid, slice(None))                          # check them all first
    size = len(grid['gamma'])
    t0 = time.perf_counter()
    with _cluster(setup) as cluster:
        paths = run_batches(cluster, task, (plant, grid, sweep.periods, sweep.transient),
                            batches(size, setup.batch_size or GAMMA_BATCH), setup.out,
                            label, setup.resume, not setup.quiet, 'point')
    wall = time.perf_counter() - t0
    _write_run(setup, label, wall, size)
    return grid, wall, [np.load(p) for p in paths]


def bifurcation(setup: SweepSetup, sweep: GammaSweep) -> str:
    """The bifurcation diagram: DIR/bifurcation.csv (gamma, period, x, x_dot at every
    stroboscopic time 2 pi n/Omega after the transient) and .png; returns the summary."""
    grid, wall, results = _run_over_gamma(setup, sweep, _poincare_task, 'bifurcation')
    gammas = grid['gamma']
    xs = np.concatenate([r[0] for r in results])
    vs = np.concatenate([r[1] for r in results])
    with open(os.path.join(setup.out, 'bifurcation.csv'), 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(['gamma', 'period', 'x', 'x_dot'])
        for i, g in enumerate(gammas):
            for n in range(sweep.periods):
                w.writerow([repr(float(g)), sweep.transient + n + 1, repr(float(xs[i, n])),
                            repr(float(vs[i, n]))])
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 6))
    ax.plot(np.repeat(gammas, sweep.periods), xs.ravel(), ',k', alpha=0.5)
    ax.set_xlabel('gamma (forcing amplitude)')
    ax.set_ylabel('x at tau = 2 pi n / Omega')
    ax.set_title(f'Bifurcation diagram of the uncontrolled truss ({len(gammas)} gamma values, '
                 f'{sweep.periods} periods after {sweep.transient})')
    _save(fig, os.path.join(setup.out, 'bifurcation.png'))
    # distinct stroboscopic values per gamma: 1 = period-1 orbit, many = chaos/quasi-periodic
    distinct = [len(np.unique(np.round(row, 6))) for row in xs]
    return '\n'.join([
        f'bifurcation: {len(gammas)} gamma values in [{sweep.gamma_min:g}, '
        f'{sweep.gamma_max:g}], {sweep.transient} + {sweep.periods} periods, {wall:.1f} s',
        f'  period-1 (one Poincare point): {sum(d == 1 for d in distinct)}; '
        f'>= {sweep.periods // 2} distinct points: '
        f'{sum(d >= sweep.periods // 2 for d in distinct)}',
        f'  wrote {setup.out}/bifurcation.csv, bifurcation.png'])


def lyapunov(setup: SweepSetup, sweep: GammaSweep) -> str:
    """The largest Lyapunov exponent over the gamma grid (gamma x xi with ``xi_points``):
    DIR/lyapunov.csv and .png; returns the summary."""
    grid, wall, results = _run_over_gamma(setup, sweep, _lyapunov_task, 'lyapunov')
    lle = np.concatenate(results)
    names = list(grid)
    with open(os.path.join(setup.out, 'lyapunov.csv'), 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(names + ['lle'])
        for i, v in enumerate(lle):
            w.writerow([repr(float(grid[k][i])) for k in names] + [repr(float(v))])
    plt = _pyplot()
    gammas = grid['gamma']
    if 'xi' in grid:                                           # the Lyapunov map
        shape = (sweep.points, sweep.xi_points)
        fig, ax = plt.subplots(figsize=(10, 6))
        mesh = ax.pcolormesh(gammas.reshape(shape), grid['xi'].reshape(shape),
                             lle.reshape(shape), cmap='RdBu_r', shading='nearest',
                             vmin=-np.max(np.abs(lle)), vmax=np.max(np.abs(lle)))
        fig.colorbar(mesh, ax=ax, label='largest Lyapunov exponent (1/tau)')
        ax.contour(gammas.reshape(shape), grid['xi'].reshape(shape), lle.reshape(shape),
                   levels=[0.0], colors='k', linewidths=0.6)
        ax.set_ylabel('xi (damping)')
    else:
        fig, ax = plt.subplots(figsize=(10, 4))
        ax.plot(gammas, lle, '.-', ms=2, lw=0.6)
        ax.axhline(0.0, color='k', lw=0.8)
        ax.set_ylabel('largest Lyapunov exponent (1/tau)')
    ax.set_xlabel('gamma (forcing amplitude)')
    ax.set_title(f'Largest Lyapunov exponent, uncontrolled truss ({len(lle)} points, '
                 f'{sweep.periods} periods after {sweep.transient})')
    _save(fig, os.path.join(setup.out, 'lyapunov.png'))
    positive = gammas[lle > 0]
    return '\n'.join([
        f'lyapunov: {len(lle)} points, gamma in [{sweep.gamma_min:g}, {sweep.gamma_max:g}]'
        + (f' x xi in [{sweep.xi_min:g}, {sweep.xi_max:g}]' if 'xi' in grid else '')
        + f', {sweep.transient} + {sweep.periods} periods, {wall:.1f} s',
        f'  LLE > 0 (chaotic) at {len(positive)} of them'
        + (f', gamma {positive.min():.4g} .. {positive.max():.4g}' if len(positive) else '')
        + f'; max LLE {np.max(lle):.4g} at gamma = {gammas[np.argmax(lle)]:.4g}',
        f'  wrote {setup.out}/lyapunov.csv, lyapunov.png'])


# ----------------------------------------------------------------- monte carlo

DRAWN = ('alpha2', 'alpha3', 'gamma', 'xi')
COLUMNS = ('scenario', 'mode') + DRAWN + METRIC_KEYS + THEOREM_KEYS
INTEGER_COLUMNS = ('scenario', 'snap_through_count', 'theorem_holds')


def draw_scenarios(plant: PlantConfig, spreads: Dict[str, float], seed: int, total: int,
                   part: slice) -> Dict[str, np.ndarray]:
    """The drawn parameters of scenarios ``part`` (whole RANDOM_BLOCKs but for the last).

    Block j = scenarios [j B, (j + 1) B) draws from default_rng(SeedSequence(seed,
    spawn_key=(j,))), the j-th child of SeedSequence(seed).spawn: per parameter in DRAWN
    order, value * uniform(1 - spread, 1 + spread, block size).
    """
    if part.start % RANDOM_BLOCK:
        raise ValueError(f'a Monte Carlo batch starts at a multiple of {RANDOM_BLOCK}')
    out = {k: [] for k in DRAWN}
    for start in range(part.start, part.stop, RANDOM_BLOCK):
        size = min(start + RANDOM_BLOCK, total) - start
        rng = np.random.default_rng(np.random.SeedSequence(seed,
                                                           spawn_key=(start // RANDOM_BLOCK,)))
        for k in DRAWN:
            f = spreads[k]
            out[k].append(getattr(plant.truss, k) * rng.uniform(1.0 - f, 1.0 + f, size))
    return {k: np.concatenate(v)[:part.stop - part.start] for k, v in out.items()}


def _montecarlo_task(plant: PlantConfig, controller: ControllerConfig, modes: Sequence[str],
                     spreads: Dict[str, float], seed: int, total: int, periods: float,
                     part: slice) -> np.ndarray:
    """Rows (COLUMNS, floats) of scenarios ``part`` x ``modes``, scenario-major."""
    drawn = draw_scenarios(plant, spreads, seed, total, part)
    k = len(modes)
    plants = batch.PlantBatch.from_config(plant, **{p: np.repeat(v, k) for p, v in
                                                    drawn.items()})
    controllers = batch.ControllerBatch.from_config(controller, mode=list(modes) *
                                                    (part.stop - part.start))
    metrics = batch.simulate_batch(plants, controllers, periods, theorem=True).metrics
    scenario = np.repeat(np.arange(part.start, part.stop), k).astype(float)
    return np.column_stack([scenario, controllers.mode.astype(float)]
                           + [getattr(plants, p) for p in DRAWN]
                           + [metrics[m].astype(float) for m in METRIC_KEYS + THEOREM_KEYS])


def _csv_rows(table: np.ndarray) -> Iterator[list]:
    for row in table:
        yield [MODES[int(v)] if k == 'mode' else int(v) if k in INTEGER_COLUMNS
               else repr(float(v)) for k, v in zip(COLUMNS, row)]


def montecarlo(setup: SweepSetup, study: MonteCarloStudy) -> str:
    """Every random plant under each of ``study.modes``: DIR/montecarlo.csv (COLUMNS, a row
    per scenario and mode), montecarlo.png, theorem.png and summary.json; returns the
    summary. A spread outside [0, 1) raises ValueError naming it (as its option)."""
    for f, name in ((study.spread, '--spread'), (study.gamma_spread, '--gamma-spread'),
                    (study.xi_spread, '--xi-spread')):
        if not 0.0 <= f < 1.0:
            raise ValueError(f'{name} = {f} must be in [0, 1)')
    plant, controller, _ = load_scenario(setup.params, setup.overrides)
    spreads = {'alpha2': study.spread, 'alpha3': study.spread, 'gamma': study.gamma_spread,
               'xi': study.xi_spread}
    for k in DRAWN:                                            # the extremes are valid
        batch.PlantBatch.from_config(plant, **{k: [getattr(plant.truss, k) * (1 + s * spreads[k])
                                                   for s in (-1, 1)]})
    n = study.scenarios
    parts = batches(n, setup.batch_size or 10 * RANDOM_BLOCK, RANDOM_BLOCK)
    t0 = time.perf_counter()
    with _cluster(setup) as cluster:
        paths = run_batches(cluster, _montecarlo_task,
                            (plant, controller.config, tuple(study.modes), spreads, study.seed,
                             n, study.periods),
                            parts, setup.out, 'montecarlo', setup.resume, not setup.quiet,
                            'scenario')
    wall = time.perf_counter() - t0
    runs = n * len(study.modes)
    summary = {'scenarios': n, 'periods': study.periods, 'modes': list(study.modes),
               'runs': runs, 'seed': study.seed, 'random_block': RANDOM_BLOCK,
               'spread': spreads, 'per_mode': {}}
    with open(os.path.join(setup.out, 'montecarlo.csv'), 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for path in paths:                                     # streamed, batch by batch
            w.writerows(_csv_rows(np.load(path)))
    # the client holds one or two columns of the results at a time, never the whole table
    modes = column(paths, 'mode')
    selections = {mode: modes == MODES.index(mode) for mode in study.modes}
    for mode in study.modes:
        summary['per_mode'][mode] = {}
    for k in HISTOGRAM_KEYS:
        values = column(paths, k)
        for mode, sel in selections.items():
            summary['per_mode'][mode][k] = {'median': float(np.median(values[sel])),
                                            'p95': float(np.percentile(values[sel], 95)),
                                            'max': float(np.max(values[sel]))}
    snap = column(paths, 'snap_through_count')
    for mode, sel in selections.items():
        summary['per_mode'][mode]['runs_with_snap_through'] = int(np.count_nonzero(snap[sel]))
    del snap
    summary['theorem'] = theorem_summary(paths, study.modes, n)
    if study.check:
        summary['check'] = check_against_scalar(study, plant, controller.config, paths, runs)
    _histograms(setup.out, study, paths, modes)
    del modes, selections
    _theorem_plot(setup.out, study, paths)
    with open(os.path.join(setup.out, 'summary.json'), 'w', encoding='utf-8') as f:
        json.dump(summary, f, indent=2)
        f.write('\n')
    run = _write_run(setup, 'montecarlo', wall, runs)
    return (format_summary(summary, run) + f'\n  wrote {setup.out}/montecarlo.csv, '
            'montecarlo.png, theorem.png, summary.json, run.json')


def _write_run(setup: SweepSetup, command: str, wall: float, items: int) -> dict:
    """DIR/run.json: how this run went (wall time, cluster, client memory), not results."""
    run = {'command': command, 'wall_seconds': wall, 'items_per_second': items / wall,
           'compute_seconds': COMPUTE_SECONDS.get(command),
           'workers': setup.workers, 'scheduler': setup.scheduler,
           'batch_size': setup.batch_size, 'resume': setup.resume,
           'client_max_rss_mib': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    os.makedirs(setup.out, exist_ok=True)
    with open(os.path.join(setup.out, 'run.json'), 'w', encoding='utf-8') as f:
        json.dump(run, f, indent=2)
        f.write('\n')
    return run


def _cluster(setup: SweepSetup) -> Cluster:
    cluster = Cluster(setup.workers, setup.scheduler, f'{setup.connect_timeout:g}s')
    if not setup.quiet:
        print(cluster.describe(), file=sys.stderr, flush=True)
    return cluster


HISTOGRAM_KEYS = ('max_abs_error', 'rms_error', 'rms_force', 'max_abs_force')
THEOREM_PLOT_POINTS = 20000      # per mode at most; beyond, every k-th scenario is drawn


def column(paths: Sequence[str], name: str) -> np.ndarray:
    """Column ``name`` of every run in the batch files ``paths``, read batch by batch: the
    client holds one batch and the column (8 MB per 10^6 runs). (A memory map would not do:
    a column of the row-major batches touches every page, and all files count as resident.)"""
    i = COLUMNS.index(name)
    return np.concatenate([np.load(p)[:, i].copy() for p in paths])


def theorem_summary(paths: Sequence[str], modes: Sequence[str], n: int) -> dict:
    """Theorem 1 over the scenarios: per mode the fraction where the bound holds; the
    Corollary: per compensated mode against 'fl' (same plant), the fractions where its
    epsilon is below FL's delta and where its max |x~| is below FL's."""
    def c(name: str) -> np.ndarray:                 # (scenarios, modes), one at a time
        return column(paths, name).reshape(n, len(modes))

    out = {'per_mode': {m: {} for m in modes}}
    for key, name, reduce in (('theorem_holds_fraction', 'theorem_holds', np.mean),
                              ('epsilon_median', 'epsilon', np.median),
                              ('bound_x_median', 'bound_x', np.median),
                              ('sampled_loop_residual_max', 'sampled_loop_residual', np.max)):
        values = c(name)
        for j, m in enumerate(modes):
            out['per_mode'][m][key] = float(reduce(values[:, j]))
    if 'fl' in modes:
        fl = list(modes).index('fl')
        eps, err = c('epsilon'), c('max_abs_error')
        out['corollary_against_fl'] = {
            m: {'epsilon_below_delta_fraction': float(np.mean(eps[:, j] < eps[:, fl])),
                'error_below_fl_fraction': float(np.mean(err[:, j] < err[:, fl]))}
            for j, m in enumerate(modes) if m not in ('fl', 'off')}
    return out


def _theorem_plot(out: str, study: MonteCarloStudy, paths: Sequence[str]) -> None:
    """DIR/theorem.png: measured max |x~| against the bound eps/lambda^2, per mode."""
    n, k = study.scenarios, len(study.modes)
    stride = max(1, math.ceil(n / THEOREM_PLOT_POINTS))
    drawn = {}
    for name in ('bound_x', 'max_abs_error'):      # the extremes from every run
        values = column(paths, name).reshape(n, k)
        drawn[name] = values[::stride].copy()
        if name == 'bound_x':
            hi_bound = float(np.max(values))
        else:
            positive = values[values > 0]
            lo = float(np.min(positive)) if len(positive) else 1e-9
        del values
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 6))
    for j, mode in enumerate(study.modes):
        ax.loglog(drawn['bound_x'][:, j], drawn['max_abs_error'][:, j], '.', ms=2, alpha=0.5,
                  label=mode, rasterized=True)
    hi = max(hi_bound, lo * 10)
    ax.loglog([lo, hi], [lo, hi], 'k-', lw=0.8, label='max |x~| = eps/lambda^2')
    ax.set_xlabel('Theorem 1 bound eps / lambda^2 (eps = max |d - d_hat|, last half)')
    ax.set_ylabel('measured max |x~| (last half)')
    shown = '' if stride == 1 else f' (every {stride}th drawn)'
    ax.set_title(f'Theorem 1 on {n} random plants{shown}: below the line it holds')
    ax.legend(fontsize=8, markerscale=4)
    fig.tight_layout()
    _save(fig, os.path.join(out, 'theorem.png'))


def check_against_scalar(study: MonteCarloStudy, plant: PlantConfig,
                         controller: ControllerConfig, paths: Sequence[str],
                         runs: int) -> dict:
    """Rerun ``study.check`` random rows with the scalar core; the largest deviations."""
    rng = np.random.default_rng([study.seed, 1])
    rows = np.sort(rng.choice(runs, size=min(study.check, runs), replace=False))
    picked, offset = [], 0
    for path in paths:
        table = np.load(path, mmap_mode='r')
        picked += [np.array(table[i - offset]) for i in rows
                   if offset <= i < offset + len(table)]
        offset += len(table)
    dev = {k: 0.0 for k in METRIC_KEYS}
    for row in picked:
        values = dict(zip(COLUMNS, row))
        truss = replace(plant.truss, **{k: float(values[k]) for k in DRAWN})
        plants = batch.PlantBatch.from_config(PlantConfig(truss, plant.initial_state,
                                                          plant.plant_rate_factor), size=1)
        ctls = batch.ControllerBatch.from_config(controller, mode=[int(values['mode'])])
        ref = batch.scalar_reference(plants, ctls, 0, study.periods)
        for k in METRIC_KEYS:
            dev[k] = max(dev[k], abs(float(values[k]) - float(ref[k])))
    return {'rows': [int(i) for i in rows],
            'modes': sorted({MODES[int(r[1])] for r in picked}),
            'max_abs_deviation': dev, 'max_abs_deviation_all': max(dev.values())}


def format_summary(s: dict, run: dict) -> str:
    """The printed summary: runs, speed, one line per mode, the scalar check."""
    where = run['scheduler'] or f"LocalCluster of {run['workers']} workers"
    lines = [f"montecarlo: {s['scenarios']} scenarios x {len(s['modes'])} modes = {s['runs']} "
             f"runs of {s['periods']:g} periods in {run['wall_seconds']:.1f} s "
             f"({run['items_per_second']:.0f} runs/s, {where})",
             '| mode | max_abs_error median / p95 / max | rms_error median / p95 | '
             'rms_force median | max_abs_force max | runs with snap-through |',
             '|---|---|---|---|---|---|']
    for mode, m in s['per_mode'].items():
        a, r = m['max_abs_error'], m['rms_error']
        lines.append(f"| {mode} | {a['median']:.3g} / {a['p95']:.3g} / {a['max']:.3g} | "
                     f"{r['median']:.3g} / {r['p95']:.3g} | {m['rms_force']['median']:.3g} | "
                     f"{m['max_abs_force']['max']:.3g} | {m['runs_with_snap_through']} |")
    t = s.get('theorem')
    if t:
        held = ', '.join(f"{m} {100 * v['theorem_holds_fraction']:.1f} %"
                         for m, v in t['per_mode'].items())
        lines.append("Theorem 1 (|x~| <= eps/lambda^2, |x~'| <= 2 eps/lambda, last half) "
                     f'holds in: {held}')
        for m, v in t.get('corollary_against_fl', {}).items():
            lines.append(f"Corollary, {m} against fl: eps < delta in "
                         f"{100 * v['epsilon_below_delta_fraction']:.1f} %, smaller max |x~| in "
                         f"{100 * v['error_below_fl_fraction']:.1f} % of the plants")
    if 'check' in s:
        c = s['check']
        lines.append(f"scalar check: {len(c['rows'])} runs ({', '.join(c['modes'])}) recomputed "
                     f"with closed_loop.simulate: max |deviation| of the metrics = "
                     f"{c['max_abs_deviation_all']:.3g}")
    return '\n'.join(lines)


def _histograms(out: str, study: MonteCarloStudy, paths: Sequence[str],
                modes: np.ndarray) -> None:
    """DIR/montecarlo.png: per mode, histograms of four metrics of the batch files ``paths``
    (one column read at a time; ``modes``: the MODES index of each run)."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    for ax, key in zip(axes.ravel(), HISTOGRAM_KEYS):
        values = np.abs(column(paths, key))
        positive = values[values > 0]
        lo = positive.min() if len(positive) else 1e-12
        hi = max(values.max(), lo * 10)
        bins = np.geomspace(lo, hi, 50)
        for mode in study.modes:
            v = values[modes == MODES.index(mode)]
            ax.hist(np.clip(v, lo, hi), bins=bins, histtype='step', lw=1.4, label=mode)
        ax.set_xscale('log')
        ax.set_xlabel(key + (' (last half)' if key != 'x_final' else ''))
        ax.set_ylabel('runs')
        ax.legend(fontsize=8)
    fig.suptitle(f'Monte Carlo: {study.scenarios} plants, alpha2, alpha3 within '
                 f'+-{100 * study.spread:g} %, {study.periods:g} periods')
    fig.tight_layout()
    _save(fig, os.path.join(out, 'montecarlo.png'))


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: str) -> None:
    fig.savefig(path, dpi=120)
    import matplotlib.pyplot as plt
    plt.close(fig)
