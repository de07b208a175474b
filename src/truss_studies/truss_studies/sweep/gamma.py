"""Sweeps of the uncontrolled truss over the forcing amplitude gamma (and the damping xi).

The bifurcation diagram (:func:`bifurcation`, the stroboscopic Poincare map x(2 pi n/Omega))
and the largest Lyapunov exponent (:func:`lyapunov`), on the batch functions of
:mod:`truss_plant.core.chaos`.
"""

import csv
import os
from typing import Dict

import numpy as np

from truss_plant.core import chaos
from truss_plant.core.batch import PlantBatch
from truss_plant.core.divergence import within_bound
from truss_plant.core.model import PlantConfig
from truss_studies.scenario import load_scenario
from truss_studies.sweep import figures
from truss_studies.sweep.cluster import batches, run_on_dask, write_run
from truss_studies.sweep.options import GammaSweep, SweepSetup

GAMMA_BATCH = 64           # grid points per task


def _grid(sweep: GammaSweep) -> Dict[str, np.ndarray]:
    """Return the parameter grid: gamma, or gamma x xi (gamma-major) for a Lyapunov map."""
    gammas = np.linspace(sweep.gamma_min, sweep.gamma_max, sweep.points)
    if sweep.xi_points:
        xis = np.linspace(sweep.xi_min, sweep.xi_max, sweep.xi_points)
        return {'gamma': np.repeat(gammas, len(xis)), 'xi': np.tile(xis, len(gammas))}
    return {'gamma': gammas}


def _plants(plant: PlantConfig, grid: Dict[str, np.ndarray], part: slice):
    return PlantBatch.from_config(plant, **{k: v[part] for k, v in grid.items()})


def _poincare_task(plant: PlantConfig, grid: Dict[str, np.ndarray], periods: int,
                   transient: int, part: slice) -> np.ndarray:
    return np.stack(chaos.poincare_batch(_plants(plant, grid, part), periods, transient))


def _lyapunov_task(plant: PlantConfig, grid: Dict[str, np.ndarray], periods: int,
                   transient: int, part: slice) -> np.ndarray:
    return chaos.largest_lyapunov_batch(_plants(plant, grid, part), periods, transient)


def _run_over_gamma(setup: SweepSetup, sweep: GammaSweep, task, label: str):
    """Run ``task`` over the grid on the cluster and write DIR/run.json.

    Returns (grid, wall seconds, per-batch results in grid order).
    """
    plant, _, _ = load_scenario(setup.params, setup.overrides)
    grid = _grid(sweep)
    _plants(plant, grid, slice(None))                          # check them all first
    size = len(grid['gamma'])
    done = run_on_dask(setup, label, task, (plant, grid, sweep.periods, sweep.transient),
                       batches(size, setup.batch_size or GAMMA_BATCH), 'point')
    write_run(setup, label, done, size)
    return grid, done.wall_seconds, [np.load(p) for p in done.paths]


def bifurcation(setup: SweepSetup, sweep: GammaSweep) -> str:
    """Compute the bifurcation diagram of the uncontrolled truss over gamma.

    Writes DIR/bifurcation.csv (gamma, period, x, x_dot at every stroboscopic time
    tau = 2 pi n/Omega after the transient), bifurcation.png and run.json; returns the
    printed summary (how many gamma values show a period-1 orbit, how many show many points,
    how many diverged: a stroboscopic state beyond the divergence bound).
    """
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
    diverged = ~within_bound(xs, vs).all(axis=1)
    figures.bifurcation_figure(setup.out, sweep, gammas, xs, int(np.count_nonzero(diverged)))
    # distinct stroboscopic values per gamma: 1 = period-1 orbit, many = chaos/quasi-periodic
    distinct = [len(np.unique(np.round(row, 6))) for row in xs[~diverged]]
    return '\n'.join([
        f'bifurcation: {len(gammas)} gamma values in [{sweep.gamma_min:g}, '
        f'{sweep.gamma_max:g}], {sweep.transient} + {sweep.periods} periods, {wall:.1f} s',
        f'  period-1 (one Poincare point): {sum(d == 1 for d in distinct)}; '
        f'>= {sweep.periods // 2} distinct points: '
        f'{sum(d >= sweep.periods // 2 for d in distinct)}; diverged: '
        f'{int(np.count_nonzero(diverged))}',
        f'  wrote {setup.out}/bifurcation.csv, bifurcation.png'])


def lyapunov(setup: SweepSetup, sweep: GammaSweep) -> str:
    """Compute the largest Lyapunov exponent (1/tau) of the uncontrolled truss.

    The grid is gamma, or gamma x xi with ``sweep.xi_points`` (a Lyapunov map). Writes
    DIR/lyapunov.csv (gamma[, xi], lle), lyapunov.png and run.json; returns the printed
    summary (where the exponent is positive: chaos; how many points diverged: lle NaN).
    """
    grid, wall, results = _run_over_gamma(setup, sweep, _lyapunov_task, 'lyapunov')
    lle = np.concatenate(results)
    names = list(grid)
    with open(os.path.join(setup.out, 'lyapunov.csv'), 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(names + ['lle'])
        for i, v in enumerate(lle):
            w.writerow([repr(float(grid[k][i])) for k in names] + [repr(float(v))])
    figures.lyapunov_figure(setup.out, sweep, grid, lle)
    gammas = grid['gamma']
    positive = gammas[lle > 0]
    diverged = int(np.count_nonzero(np.isnan(lle)))
    top = (f'max LLE {np.nanmax(lle):.4g} at gamma = {gammas[np.nanargmax(lle)]:.4g}'
           if diverged < len(lle) else 'no exponent')
    return '\n'.join([
        f'lyapunov: {len(lle)} points, gamma in [{sweep.gamma_min:g}, {sweep.gamma_max:g}]'
        + (f' x xi in [{sweep.xi_min:g}, {sweep.xi_max:g}]' if 'xi' in grid else '')
        + f', {sweep.transient} + {sweep.periods} periods, {wall:.1f} s',
        f'  LLE > 0 (chaotic) at {len(positive)} of them'
        + (f', gamma {positive.min():.4g} .. {positive.max():.4g}' if len(positive) else '')
        + f'; {top}; diverged (no exponent): {diverged}',
        f'  wrote {setup.out}/lyapunov.csv, lyapunov.png'])
