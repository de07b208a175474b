"""The figures of the sweeps, in the output directory DIR.

bifurcation.png, lyapunov.png, montecarlo.png and theorem.png.
"""

import math
import os
from typing import Dict, Sequence

import numpy as np

from fuzzy_fl_controller.core.controller import law_names
from truss_studies.figures import pyplot, save_figure
from truss_studies.sweep.options import GammaSweep, MonteCarloStudy
from truss_studies.sweep.table import HISTOGRAM_KEYS, column

DPI = 120
THEOREM_PLOT_POINTS = 20000      # per mode at most; beyond, every k-th scenario is drawn


def bifurcation_figure(out: str, sweep: GammaSweep, gammas: np.ndarray,
                       xs: np.ndarray, diverged: int = 0) -> None:
    """Draw DIR/bifurcation.png.

    ``xs[i]``: x at the stroboscopic times tau = 2 pi n/Omega for the forcing amplitude
    ``gammas[i]``; ``diverged`` gamma values diverged (counted in the title).
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(10, 6))
    ax.plot(np.repeat(gammas, sweep.periods), xs.ravel(), ',k', alpha=0.5)
    ax.set_xlabel('gamma (forcing amplitude)')
    ax.set_ylabel('x at tau = 2 pi n / Omega')
    ax.set_title(f'Bifurcation diagram of the uncontrolled truss ({len(gammas)} gamma values, '
                 f'{sweep.periods} periods after {sweep.transient}, {diverged} diverged)')
    save_figure(fig, os.path.join(out, 'bifurcation.png'), DPI)


def lyapunov_figure(out: str, sweep: GammaSweep, grid: Dict[str, np.ndarray],
                    lle: np.ndarray) -> None:
    """Draw DIR/lyapunov.png.

    The largest Lyapunov exponent ``lle`` (1/tau) over gamma, or a map over gamma x xi when
    ``grid`` has xi (gamma-major); NaN (a point that diverged) is left blank and counted.
    """
    plt = pyplot()
    gammas = grid['gamma']
    if 'xi' in grid:
        shape = (sweep.points, sweep.xi_points)
        fig, ax = plt.subplots(figsize=(10, 6))
        mesh = ax.pcolormesh(gammas.reshape(shape), grid['xi'].reshape(shape),
                             lle.reshape(shape), cmap='RdBu_r', shading='nearest',
                             vmin=-np.nanmax(np.abs(lle), initial=0.0),
                             vmax=np.nanmax(np.abs(lle), initial=0.0))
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
                 f'{sweep.periods} periods after {sweep.transient}, '
                 f'{np.count_nonzero(np.isnan(lle))} diverged)')
    save_figure(fig, os.path.join(out, 'lyapunov.png'), DPI)


def histograms_figure(out: str, study: MonteCarloStudy, paths: Sequence[str],
                      modes: np.ndarray) -> None:
    """Draw DIR/montecarlo.png.

    Per mode, histograms of the HISTOGRAM_KEYS metrics of the batch files ``paths`` (one
    column read at a time; ``modes``: the law_names() index of each run) over the runs that did
    not diverge; the legend counts those that did.
    """
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    kept = column(paths, 'diverged') == 0.0
    names = law_names()
    labels = {mode: f'{mode} ({np.count_nonzero(~kept[modes == names.index(mode)])} diverged)'
              for mode in study.modes}
    for ax, key in zip(axes.ravel(), HISTOGRAM_KEYS):
        values = np.abs(column(paths, key))
        positive = values[kept & (values > 0)]
        lo = positive.min() if len(positive) else 1e-12
        hi = max(values[kept].max(initial=0.0), lo * 10)
        bins = np.geomspace(lo, hi, 50)
        for mode in study.modes:
            v = values[kept & (modes == law_names().index(mode))]
            ax.hist(np.clip(v, lo, hi), bins=bins, histtype='step', lw=1.4, label=labels[mode])
        ax.set_xscale('log')
        ax.set_xlabel(key + (' (last half)' if key != 'x_final' else ''))
        ax.set_ylabel('runs')
        ax.legend(fontsize=8)
    fig.suptitle(f'Monte Carlo: {study.scenarios} plants, alpha2, alpha3 within '
                 f'+-{100 * study.spread:g} %, {study.periods:g} periods')
    fig.tight_layout()
    save_figure(fig, os.path.join(out, 'montecarlo.png'), DPI)


def theorem_figure(out: str, study: MonteCarloStudy, paths: Sequence[str]) -> None:
    """Draw DIR/theorem.png.

    Measured max |x~| against the bound epsilon/lambda^2 of Theorem 1, per mode (at most
    THEOREM_PLOT_POINTS scenarios drawn per mode; the axes span every run that did not
    diverge: a diverged run's max |x~| is inf, counted in the title, not drawn).
    """
    n, k = study.scenarios, len(study.modes)
    stride = max(1, math.ceil(n / THEOREM_PLOT_POINTS))
    diverged = column(paths, 'diverged') != 0.0
    drawn = {}
    for name in ('bound_x', 'max_abs_error'):
        values = np.where(diverged, np.nan, column(paths, name)).reshape(n, k)
        drawn[name] = values[::stride].copy()
        if name == 'bound_x':
            hi_bound = float(np.nanmax(values, initial=0.0))
        else:
            positive = values[values > 0]
            lo = float(np.min(positive)) if len(positive) else 1e-9
        del values
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 6))
    for j, mode in enumerate(study.modes):
        ax.loglog(drawn['bound_x'][:, j], drawn['max_abs_error'][:, j], '.', ms=2, alpha=0.5,
                  label=mode, rasterized=True)
    hi = max(hi_bound, lo * 10)
    ax.loglog([lo, hi], [lo, hi], 'k-', lw=0.8, label='max |x~| = eps/lambda^2')
    ax.set_xlabel('Theorem 1 bound eps / lambda^2 (eps = max |d - d_hat|, last half)')
    ax.set_ylabel('measured max |x~| (last half)')
    shown = '' if stride == 1 else f' (every {stride}th drawn)'
    ax.set_title(f'Theorem 1 on {n} random plants{shown}, {np.count_nonzero(diverged)} runs '
                 'diverged: below the line it holds')
    ax.legend(fontsize=8, markerscale=4)
    fig.tight_layout()
    save_figure(fig, os.path.join(out, 'theorem.png'), DPI)
