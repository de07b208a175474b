"""Monte Carlo over random plants under each control mode.

alpha2, alpha3 (and optionally gamma, xi) are drawn uniformly around the parameter file's
values (:func:`draw_scenarios`), every plant run under each control mode on the batch
engine, with the metrics, Theorem 1 and its Corollary over the plants and optionally a check
of random runs against the scalar core (:func:`check_against_scalar`).

The random parameters of block j (RANDOM_BLOCK scenarios) come from the j-th child of
SeedSequence(seed).spawn, so the results are bit-identical for any number of workers, batch
size and cluster.
"""

import csv
from dataclasses import replace
import json
import math
import os
from typing import Dict, Sequence

import numpy as np

from fuzzy_fl_controller.core import batch
from fuzzy_fl_controller.core.controller import ControllerConfig, law_names
from fuzzy_fl_controller.core.metrics import DIVERGENCE_KEYS, METRIC_KEYS, THEOREM_KEYS
from truss_plant.core.model import PlantConfig
from truss_studies.scenario import load_scenario
from truss_studies.sweep import figures
from truss_studies.sweep.cluster import batches, run_on_dask, write_run
from truss_studies.sweep.options import MonteCarloStudy, SweepSetup
from truss_studies.sweep.table import COLUMNS, DRAWN, HISTOGRAM_KEYS, column, csv_rows
from truss_studies.sweep.theorem import theorem_summary

RANDOM_BLOCK = 1000        # scenarios per random stream (SeedSequence child)


def draw_scenarios(plant: PlantConfig, spreads: Dict[str, float], seed: int, total: int,
                   part: slice) -> Dict[str, np.ndarray]:
    """Draw the parameters of scenarios ``part`` (whole RANDOM_BLOCKs but for the last).

    Block j = scenarios [j B, (j + 1) B) draws from default_rng(SeedSequence(seed,
    spawn_key=(j,))), the j-th child of SeedSequence(seed).spawn: per parameter in DRAWN
    order, value * uniform(1 - spread, 1 + spread, block size). ValueError when ``part``
    does not start at a multiple of RANDOM_BLOCK.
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
    """Return the rows (COLUMNS, floats) of scenarios ``part`` x ``modes``, scenario-major."""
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
                           + [metrics[m].astype(float)
                              for m in METRIC_KEYS + DIVERGENCE_KEYS + THEOREM_KEYS])


def _check_spread_ranges(study: MonteCarloStudy) -> None:
    """Raise ValueError naming the option of a spread outside [0, 1)."""
    for f, name in ((study.spread, '--spread'), (study.gamma_spread, '--gamma-spread'),
                    (study.xi_spread, '--xi-spread')):
        if not 0.0 <= f < 1.0:
            raise ValueError(f'{name} = {f} must be in [0, 1)')


def _spreads(study: MonteCarloStudy, plant: PlantConfig) -> Dict[str, float]:
    """Return the spread (a fraction) of each DRAWN parameter.

    ParameterError when the extremes of a parameter's range make an invalid plant.
    """
    spreads = {'alpha2': study.spread, 'alpha3': study.spread, 'gamma': study.gamma_spread,
               'xi': study.xi_spread}
    for k in DRAWN:                                            # the extremes are valid
        batch.PlantBatch.from_config(plant, **{k: [getattr(plant.truss, k) * (1 + s * spreads[k])
                                                   for s in (-1, 1)]})
    return spreads


def _per_mode(paths: Sequence[str], modes: np.ndarray, study_modes: Sequence[str]) -> dict:
    """Summarize the runs per mode.

    The number of runs that diverged (``runs_diverged``); median, 95th percentile and max of
    each HISTOGRAM_KEYS metric over the runs that did not (None if every run diverged: a
    diverged run's max_abs_error is inf, no figure of the others); the number of runs with
    a snap-through. The client holds one or two columns at a time.
    """
    diverged = column(paths, 'diverged') != 0.0
    selections = {mode: (modes == law_names().index(mode)) & ~diverged for mode in study_modes}
    per_mode = {mode: {'runs_diverged': int(np.count_nonzero(diverged[modes == law_names().index(
        mode)]))} for mode in study_modes}
    for k in HISTOGRAM_KEYS:
        values = column(paths, k)
        for mode, sel in selections.items():
            v = values[sel]
            per_mode[mode][k] = ({'median': float(np.median(v)),
                                  'p95': float(np.percentile(v, 95)),
                                  'max': float(np.max(v))} if v.size else None)
    snap = column(paths, 'snap_through_count')
    for mode in study_modes:
        per_mode[mode]['runs_with_snap_through'] = int(np.count_nonzero(
            snap[modes == law_names().index(mode)]))
    return per_mode


def montecarlo(setup: SweepSetup, study: MonteCarloStudy) -> str:
    """Run every random plant under each of ``study.modes``.

    Writes DIR/montecarlo.csv (COLUMNS, a row per scenario and mode, streamed batch by
    batch), montecarlo.png, theorem.png, summary.json and run.json; returns the printed
    summary (:func:`format_summary`). A spread outside [0, 1) raises ValueError naming its
    option.
    """
    _check_spread_ranges(study)
    plant, controller, _ = load_scenario(setup.params, setup.overrides)
    spreads = _spreads(study, plant)
    n = study.scenarios
    parts = batches(n, setup.batch_size or 10 * RANDOM_BLOCK, RANDOM_BLOCK)
    done = run_on_dask(setup, 'montecarlo', _montecarlo_task,
                       (plant, controller.config, tuple(study.modes), spreads, study.seed, n,
                        study.periods), parts, 'scenario')
    paths = done.paths
    runs = n * len(study.modes)
    with open(os.path.join(setup.out, 'montecarlo.csv'), 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for path in paths:
            w.writerows(csv_rows(np.load(path)))
    modes = column(paths, 'mode')
    summary = {'scenarios': n, 'periods': study.periods, 'modes': list(study.modes),
               'runs': runs, 'seed': study.seed, 'random_block': RANDOM_BLOCK,
               'spread': spreads, 'per_mode': _per_mode(paths, modes, study.modes),
               'runs_diverged': int(np.count_nonzero(column(paths, 'diverged'))),
               'theorem': theorem_summary(paths, study.modes, n)}
    if study.check:
        summary['check'] = check_against_scalar(study, plant, controller.config, paths, runs)
    figures.histograms_figure(setup.out, study, paths, modes)
    del modes
    figures.theorem_figure(setup.out, study, paths)
    with open(os.path.join(setup.out, 'summary.json'), 'w', encoding='utf-8') as f:
        json.dump(summary, f, indent=2)
        f.write('\n')
    run = write_run(setup, 'montecarlo', done, runs)
    return (format_summary(summary, run) + f'\n  wrote {setup.out}/montecarlo.csv, '
            'montecarlo.png, theorem.png, summary.json, run.json')


def check_against_scalar(study: MonteCarloStudy, plant: PlantConfig,
                         controller: ControllerConfig, paths: Sequence[str],
                         runs: int) -> dict:
    """Rerun ``study.check`` random rows of the batch files with the scalar core.

    The rows are drawn from default_rng([seed, 1]). Returns the rows, their modes and the
    largest absolute deviation of each metric of METRIC_KEYS and DIVERGENCE_KEYS (and of
    all) between the batch engine and ``closed_loop.simulate`` (0 where both agree, the inf
    max_abs_error and the NaN diverged_tau of the batch included).
    """
    rng = np.random.default_rng([study.seed, 1])
    rows = np.sort(rng.choice(runs, size=min(study.check, runs), replace=False))
    picked, offset = [], 0
    for path in paths:
        table = np.load(path, mmap_mode='r')
        picked += [np.array(table[i - offset]) for i in rows
                   if offset <= i < offset + len(table)]
        offset += len(table)
    keys = METRIC_KEYS + DIVERGENCE_KEYS
    dev = {k: 0.0 for k in keys}
    for row in picked:
        values = dict(zip(COLUMNS, row))
        truss = replace(plant.truss, **{k: float(values[k]) for k in DRAWN})
        plants = batch.PlantBatch.from_config(PlantConfig(truss, plant.initial_state,
                                                          plant.plant_rate_factor), size=1)
        ctls = batch.ControllerBatch.from_config(controller, mode=[int(values['mode'])])
        ref = batch.scalar_reference(plants, ctls, 0, study.periods)
        for k in keys:
            dev[k] = max(dev[k], _deviation(float(values[k]), ref[k]))
    return {'rows': [int(i) for i in rows],
            'modes': sorted({law_names()[int(r[1])] for r in picked}),
            'max_abs_deviation': dev, 'max_abs_deviation_all': max(dev.values())}


def _deviation(got: float, expected) -> float:
    """Return |got - expected|: 0 for equal values (inf too) and for NaN against None/NaN."""
    expected = math.nan if expected is None else float(expected)
    if got == expected or (math.isnan(got) and math.isnan(expected)):
        return 0.0
    return abs(got - expected) if not math.isnan(got - expected) else math.inf


def format_summary(s: dict, run: dict) -> str:
    """Return the printed summary of summary.json ``s`` and run.json ``run``.

    Runs and speed, a Markdown table with one row per mode (the runs that diverged, the
    figures of the others), Theorem 1, the Corollary, the scalar check.
    """
    where = run['scheduler'] or f"LocalCluster of {run['workers']} workers"
    lines = [f"montecarlo: {s['scenarios']} scenarios x {len(s['modes'])} modes = {s['runs']} "
             f"runs of {s['periods']:g} periods in {run['wall_seconds']:.1f} s "
             f"({run['items_per_second']:.0f} runs/s, {where})",
             '| mode | runs diverged | max_abs_error median / p95 / max | rms_error median / '
             'p95 | rms_force median | max_abs_force max | runs with snap-through |',
             '|---|---|---|---|---|---|---|']
    for mode, m in s['per_mode'].items():
        a, r = m['max_abs_error'], m['rms_error']
        figures = ('— | — | — | —' if a is None else
                   f"{a['median']:.3g} / {a['p95']:.3g} / {a['max']:.3g} | "
                   f"{r['median']:.3g} / {r['p95']:.3g} | {m['rms_force']['median']:.3g} | "
                   f"{m['max_abs_force']['max']:.3g}")
        lines.append(f"| {mode} | {m['runs_diverged']} | {figures} | "
                     f"{m['runs_with_snap_through']} |")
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
