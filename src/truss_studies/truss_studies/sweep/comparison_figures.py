"""The figures of a law comparison, in the output directory DIR: pareto.png, robustness.png."""

import math
import os
from typing import Sequence

import numpy as np

from truss_studies.figures import pyplot, save_figure
from truss_studies.sweep.comparison_table import run_column

DPI = 120
MARKERS = {'default': ('o', 11, 'none'), 'matched': ('s', 9, 'none'), 'paper': ('*', 13, 'k')}


def _colors(laws: Sequence[str]) -> dict:
    cycle = pyplot().rcParams['axes.prop_cycle'].by_key()['color']
    return {law: cycle[i % len(cycle)] for i, law in enumerate(laws)}


def pareto_figure(out: str, summary: dict) -> None:
    """Draw DIR/pareto.png: p95 of max |e| against the median rms force, per law and gain.

    One curve per law through its main-gain points (summary.json's ``pareto.points``),
    with its default point (circle), its matched point (square) and the paper's operating
    points (fl and fuzzy at lambda = 0.6, star) marked. A p95 of inf (more than 5 % of the
    runs diverged) is drawn at the top edge as a triangle, an rms force of 0 (``off``) at the
    left edge as a triangle; a point whose every run diverged (no force figure) is left out;
    the title counts them.
    """
    plt = pyplot()
    points = summary['pareto']['points']
    finite = [p['max_abs_error_p95'] for p in points if math.isfinite(p['max_abs_error_p95'])]
    top = 2.0 * max(finite) if finite else 1.0
    forces = [p['rms_force_median'] for p in points if p['rms_force_median'] > 0]
    left = min(forces) / 1.5 if forces else 1e-3
    colors = _colors(summary['laws'])
    fig, ax = plt.subplots(figsize=(9, 6.5))
    clipped = dropped = 0
    for law in summary['laws']:
        mine = sorted((p for p in points if p['law'] == law), key=lambda p: p['gain'] or 0.0)
        mine = [p for p in mine if not math.isnan(p['rms_force_median'])]
        dropped += sum(1 for p in points if p['law'] == law) - len(mine)
        if not mine:
            continue
        x = np.array([p['rms_force_median'] for p in mine])
        y = np.array([p['max_abs_error_p95'] for p in mine])
        inf, zero = ~np.isfinite(y), x <= 0
        clipped += int(np.count_nonzero(inf))
        y, x = np.where(inf, top, y), np.where(zero, left, x)
        gain = summary['main_gains'].get(law)
        label = law if gain is None else f"{law} ({gain['param']} "\
            f"{mine[0]['gain']:.3g}..{mine[-1]['gain']:.3g})"
        ax.plot(x, y, '.-', color=colors[law], lw=1.2, label=label)
        ax.plot(x[inf], y[inf], '^', color=colors[law], ms=8)
        ax.plot(x[zero], y[zero], '<', color=colors[law], ms=8)
        for p, xi, yi in zip(mine, x, y):
            for kind in p['kinds']:
                if kind in MARKERS:
                    marker, size, face = MARKERS[kind]
                    ax.plot([xi], [yi], marker, ms=size, mec=colors[law] if kind != 'paper'
                            else 'k', mfc=face, mew=1.5, zorder=3)
    for kind, name in (('default', "the law's defaults"), ('matched', 'matched to the budget'),
                       ('paper', 'paper: fl, fuzzy at lambda = 0.6')):
        marker, size, face = MARKERS[kind]
        ax.plot([], [], marker, ms=size, mec='k', mfc=face, ls='none', label=name)
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlabel('rms force, median over the scenarios (last half; runs that did not diverge)')
    ax.set_ylabel('max |e| (last half), 95th percentile over the scenarios (diverged: inf)')
    p = summary['pareto']
    ax.set_title(f"Pareto: {p['scenarios']} scenarios per point, alpha2, alpha3 within "
                 f"+-{100 * p['level']:g} %, {summary['periods']:g} periods\n"
                 f'{clipped} points with p95 = inf (at the top edge), {dropped} left out '
                 '(every run diverged); rms force 0 at the left edge', fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, os.path.join(out, 'pareto.png'), DPI)


def robustness_figure(out: str, summary: dict, paths: Sequence[str], combos) -> None:
    """Draw DIR/robustness.png: the distribution of max |e| per law, level and gains.

    Empirical CDFs over the scenarios of the batch files ``paths`` (``combos``: the
    combinations of their runs, scenario-major); a diverged run's inf is off the axis, so a
    curve ends below 1 by the fraction that diverged (in its label).
    """
    plt = pyplot()
    n, k = summary['scenarios'], len(combos)
    error = np.where(run_column(paths, 'diverged') != 0, np.inf,
                     run_column(paths, 'max_abs_error')).reshape(n, k)
    levels = summary['levels']
    passes = sorted({c[1] for c in combos})
    fig, axes = plt.subplots(len(passes), len(levels), figsize=(5.5 * len(levels),
                                                                4.2 * len(passes)),
                             squeeze=False)
    colors = _colors(summary['laws'])
    for j, c in enumerate(combos):
        level, matched, law = c[0], c[1], c[2]
        ax = axes[passes.index(matched), levels.index(level)]
        v = np.sort(error[:, j])
        kept = np.isfinite(v)
        ax.step(np.maximum(v[kept], 1e-12), np.arange(1, kept.sum() + 1) / n, where='post',
                color=colors.get(law, 'k'), lw=1.2,
                label=f'{law} ({100 * (1 - kept.mean()):.1f} % diverged)')
        ax.set_title(f"+-{100 * level:g} %, {('defaults', 'matched gains')[matched]}",
                     fontsize=10)
    for ax in axes.ravel():
        ax.set_xscale('log')
        ax.set_xlabel('max |e| (last half)')
        ax.set_ylabel('fraction of the scenarios')
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=7)
    fig.suptitle(f"max |e| over {n} scenarios, {summary['periods']:g} periods", fontsize=11)
    fig.tight_layout()
    save_figure(fig, os.path.join(out, 'robustness.png'), DPI)
