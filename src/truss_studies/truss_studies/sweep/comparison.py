"""Control laws compared on one set of random scenarios, at their defaults and at one budget.

The scenarios (:func:`draw_unit`, :func:`plant_parameters`): the plant's alpha2, alpha3
uniform within +-level of the controller's estimates (the controller keeps them), gamma
uniform in a range, x(0) uniform in a range with x'(0) = 0, the paper case's other
parameters. Every law runs every scenario at each level, with its defaults and with its main
gain matched to FL's rms force on the paper case (:mod:`.law_gains`); the Pareto sweep runs
each law over its main gain on the first scenarios. On Dask through :mod:`.cluster`.

The draws of scenario i depend on the seed and i only: block j = scenarios [j B, (j + 1) B)
(B = RANDOM_BLOCK) draws a whole block from the j-th child of SeedSequence(seed).spawn, so
every result is bit-identical for any number of workers, batch size and cluster, and the
levels and laws share their scenarios (common random numbers).
"""

import json
import os
import time
from typing import Dict, List, Sequence, Tuple

import numpy as np

from fuzzy_fl_controller.core import batch
from fuzzy_fl_controller.core.controller import ControllerConfig, law_names
from fuzzy_fl_controller.core.metrics import DIVERGENCE_KEYS, METRIC_KEYS, THEOREM_KEYS
from truss_plant.core.model import PlantConfig
from truss_studies.scenario import load_scenario
from truss_studies.sweep import comparison_figures
from truss_studies.sweep.cluster import BatchRun, batches, open_cluster, run_batches, write_run
from truss_studies.sweep.comparison_table import (
    RUN_COLUMNS,
    markdown,
    run_column,
    run_stats,
    write_table,
)
from truss_studies.sweep.law_gains import (
    BUDGET_LAW,
    MAIN_GAINS,
    THEOREM_LAWS,
    match_gain,
    paper_case_task,
    resolve_laws,
)
from truss_studies.sweep.monte_carlo import RANDOM_BLOCK
from truss_studies.sweep.options import CompareLawsStudy, SweepSetup

COMPARE_BATCH = 250      # scenarios per task (each x every combination of level, pass, law)
UNIT_DRAWN = ('u_alpha2', 'u_alpha3', 'gamma', 'x0')    # per scenario, in the order drawn
PARETO_COLUMNS = ('point', 'runs', 'max_abs_error_median', 'max_abs_error_p95',
                  'rms_force_median', 'divergence_rate', 'snap_through_rate')
# a combination run on every scenario: (level, matched 0/1, law, main gain or NaN,
# ControllerBatch keywords as ((key, value), ...))
Combo = Tuple[float, int, str, float, Tuple[Tuple[str, float], ...]]


def draw_unit(seed: int, part: slice, gamma_range: Sequence[float],
              x0_range: Sequence[float]) -> Dict[str, np.ndarray]:
    """Draw scenarios ``part`` (any slice of range(N)): each UNIT_DRAWN array.

    Block j draws, from default_rng(SeedSequence(seed, spawn_key=(j,))), B = RANDOM_BLOCK
    values of each in UNIT_DRAWN order: u_alpha2, u_alpha3 uniform in [-1, 1), gamma uniform
    in ``gamma_range``, x0 uniform in ``x0_range``. Whole blocks are drawn and cut, so
    scenario i is the same whatever N and ``part``.
    """
    first, last = part.start // RANDOM_BLOCK, max(part.start, part.stop - 1) // RANDOM_BLOCK
    blocks = {k: [] for k in UNIT_DRAWN}
    for j in range(first, last + 1):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(j,)))
        for k, (lo, hi) in zip(UNIT_DRAWN, ((-1.0, 1.0), (-1.0, 1.0), gamma_range, x0_range)):
            blocks[k].append(rng.uniform(lo, hi, RANDOM_BLOCK))
    a = part.start - first * RANDOM_BLOCK
    return {k: np.concatenate(v)[a:a + part.stop - part.start] for k, v in blocks.items()}


def plant_parameters(config: ControllerConfig, draws: Dict[str, np.ndarray],
                     level) -> Dict[str, np.ndarray]:
    """Return alpha2, alpha3, gamma, x0 of the scenarios ``draws`` at ``level`` (+-fraction).

    alpha = alpha_hat (1 + level u): uniform within +-level of the controller's estimate.
    """
    return {'alpha2': config.alpha2_hat * (1.0 + level * draws['u_alpha2']),
            'alpha3': config.alpha3_hat * (1.0 + level * draws['u_alpha3']),
            'gamma': draws['gamma'], 'x0': draws['x0']}


def _default_value(config: ControllerConfig, key: str) -> float:
    return float(config.lam if key == 'lam' else config.law_values[key])


def run_combos(plant: PlantConfig, config: ControllerConfig, draws: Dict[str, np.ndarray],
               combos: Sequence[Combo], periods: float) -> Tuple[Dict[str, np.ndarray], dict]:
    """Run every scenario of ``draws`` under every combination; scenario-major.

    Returns the metrics of :func:`batch.simulate_batch` (with Theorem 1) and the plant
    parameters of each run (alpha2, alpha3, gamma, x0), run n k + c being scenario n under
    combination c.
    """
    k = len(combos)
    levels = np.array([c[0] for c in combos])
    p = {key: v.ravel() for key, v in plant_parameters(
        config, {key: v[:, None] for key, v in draws.items()}, levels[None, :]).items()}
    p['gamma'] = np.repeat(draws['gamma'], k)
    p['x0'] = np.repeat(draws['x0'], k)
    plants = batch.PlantBatch.from_config(
        plant, alpha2=p['alpha2'], alpha3=p['alpha3'], gamma=p['gamma'],
        initial_state=np.column_stack([p['x0'], np.zeros_like(p['x0'])]))
    keys = sorted({key for c in combos for key, _ in c[4]})
    over = {key: np.tile([dict(c[4]).get(key, _default_value(config, key)) for c in combos],
                         len(draws['x0'])) for key in keys}
    ctls = batch.ControllerBatch.from_config(config, mode=[c[2] for c in combos]
                                             * len(draws['x0']), **over)
    return batch.simulate_batch(plants, ctls, periods, theorem=True).metrics, p


def _robustness_task(plant: PlantConfig, config: ControllerConfig, combos: Sequence[Combo],
                     study: CompareLawsStudy, part: slice) -> np.ndarray:
    """Return the rows (RUN_COLUMNS) of scenarios ``part`` x ``combos``, scenario-major."""
    draws = draw_unit(study.seed, part, study.gamma_range, study.x0_range)
    metrics, p = run_combos(plant, config, draws, combos, study.periods)
    k, n = len(combos), part.stop - part.start
    names = law_names()
    fixed = np.tile(np.array([[c[0], c[1], names.index(c[2]), c[3]] for c in combos]), (n, 1))
    return np.column_stack([np.repeat(np.arange(part.start, part.stop), k).astype(float),
                            np.tile(np.arange(k), n).astype(float), fixed]
                           + [p[key] for key in ('alpha2', 'alpha3', 'gamma', 'x0')]
                           + [metrics[m].astype(float)
                              for m in METRIC_KEYS + DIVERGENCE_KEYS + THEOREM_KEYS])


def _pareto_task(plant: PlantConfig, config: ControllerConfig, points: Sequence[Combo],
                 study: CompareLawsStudy, part: slice) -> np.ndarray:
    """Return one row (PARETO_COLUMNS) per point of ``part``, over the Pareto scenarios."""
    draws = draw_unit(study.seed, slice(0, study.pareto_scenarios), study.gamma_range,
                      study.x0_range)
    chosen = points[part]
    metrics, _ = run_combos(plant, config, draws, chosen, study.periods)
    rows = []
    for c in range(len(chosen)):
        s = run_stats({key: v[c::len(chosen)] for key, v in metrics.items()}, draws['x0'],
                      theorem=False)
        rows.append([part.start + c] + [s[key] for key in PARETO_COLUMNS[1:]])
    return np.array(rows, dtype=float)


def _robustness_combos(laws: Sequence[str], config: ControllerConfig, levels: Sequence[float],
                       matched: Dict[str, dict]) -> List[Combo]:
    """Return every (level, defaults or matched, law) combination, level-major."""
    combos = []
    for level in levels:
        for law in laws:
            gain = MAIN_GAINS.get(law)
            combos.append((float(level), 0, law,
                           np.nan if gain is None else gain.default(config), ()))
        for law, m in matched.items():
            if m['reached']:
                combos.append((float(level), 1, law, m['gain'],
                               tuple((k, float(v)) for k, v in
                                     MAIN_GAINS[law].overrides(m['gain']).items())))
    return combos


def _pareto_points(laws: Sequence[str], config: ControllerConfig, study: CompareLawsStudy,
                   matched: Dict[str, dict]) -> Tuple[List[Combo], List[dict]]:
    """Return the Pareto points (combos) and what each is (law, gain, kinds).

    Per law with a main gain: ``pareto_points`` gains log-spaced over its range, its default
    gain (run with the law's own defaults, a coupled parameter too), its matched gain and,
    for fl and fuzzy, the paper's lambda = 0.6; per law without one, its defaults.
    """
    points, info = [], []
    for law in laws:
        gain = MAIN_GAINS.get(law)
        if gain is None:
            points.append((study.pareto_level, 0, law, np.nan, ()))
            info.append({'law': law, 'gain': None, 'kinds': ['default']})
            continue
        kinds = {float(g): {'grid'} for g in np.geomspace(gain.low, gain.high,
                                                          study.pareto_points)}
        kinds.setdefault(gain.default(config), set()).add('default')
        if matched.get(law, {}).get('reached'):
            kinds.setdefault(matched[law]['gain'], set()).add('matched')
        if law in ('fl', 'fuzzy'):
            kinds.setdefault(0.6, set()).add('paper')
        for g in sorted(kinds):
            over = () if 'default' in kinds[g] else tuple(       # the law's own defaults
                (k, float(v)) for k, v in gain.overrides(g).items())
            points.append((study.pareto_level, int('matched' in kinds[g]), law, g, over))
            info.append({'law': law, 'gain': g, 'kinds': sorted(kinds[g])})
    return points, info


def check_study(study: CompareLawsStudy) -> None:
    """Raise ValueError naming the option of a value out of its range."""
    for f in tuple(study.levels) + (study.pareto_level,):
        if not 0.0 <= f < 1.0:
            raise ValueError(f'a level of {f} is not in [0, 1) (--levels, --pareto-level)')
    if not study.levels or len(set(study.levels)) != len(study.levels):
        raise ValueError(f'--levels {list(study.levels)}: one or more levels, each once')
    if not 0.0 <= study.gamma_range[0] <= study.gamma_range[1]:
        raise ValueError(f'--gamma-range {study.gamma_range}: need 0 <= low <= high')
    if not study.x0_range[0] <= study.x0_range[1]:
        raise ValueError(f'--x0-range {study.x0_range}: need low <= high')
    if not 0.0 < study.match_rtol < 1.0:
        raise ValueError(f'--match-rtol {study.match_rtol} is not in (0, 1)')
    if study.pareto_points == 1 or study.pareto_points < 0:
        raise ValueError('--pareto-points must be 0 (no Pareto sweep) or at least 2')
    if min(study.scenarios, study.pareto_scenarios) <= 0 or study.periods <= 0:
        raise ValueError('--scenarios, --pareto-scenarios and --periods must be > 0')


def _table_rows(paths: Sequence[str], combos: Sequence[Combo], n: int, laws: Sequence[str],
                levels: Sequence[float], matched: Dict[str, dict]) -> List[dict]:
    """Return the table's rows: per level, each law at its defaults, then each matched law."""
    cols = {k: run_column(paths, k).reshape(n, len(combos)) for k in (
        'max_abs_error', 'rms_force', 'max_abs_force', 'snap_through_count', 'diverged',
        'theorem_holds')}
    x0 = run_column(paths, 'x0').reshape(n, len(combos))[:, 0]
    index = {(c[0], c[1], c[2]): j for j, c in enumerate(combos)}
    rows = []
    for level in levels:
        for matched_pass in (0, 1):
            for law in laws:
                gain = MAIN_GAINS.get(law)
                if matched_pass and (gain is None or not gain.matched):
                    continue
                row = {'level': float(level), 'gains': ('default', 'matched')[matched_pass],
                       'law': law, 'gain_param': None if gain is None else gain.param,
                       'runs': 0, 'note': ''}
                j = index.get((float(level), matched_pass, law))
                if j is None:
                    rows.append(dict(row, gain=None, note='not matched: '
                                     + matched[law]['reason']))
                    continue
                row['gain'] = None if gain is None else float(combos[j][3])
                row.update(run_stats({k: v[:, j] for k, v in cols.items()}, x0,
                                     theorem=law in THEOREM_LAWS))
                rows.append(row)
    return rows


def compare_laws(setup: SweepSetup, study: CompareLawsStudy) -> str:
    """Compare the laws; write the outputs to ``setup.out`` and return the printed summary.

    compare_laws.md, compare_laws.csv (the table), summary.json (the set, the budget, the
    matched gains with their search traces, the paper case, the table, the Pareto points),
    pareto.png, robustness.png and run.json. ValueError for an option out of range or a law
    that cannot run (:func:`.law_gains.resolve_laws`).
    """
    check_study(study)
    plant, controller, _ = load_scenario(setup.params, setup.overrides)
    config = controller.config
    laws = resolve_laws(study.laws, config)
    n, phases = study.scenarios, {}
    t0 = time.perf_counter()
    with open_cluster(setup) as cluster:
        phases['cluster_start_seconds'] = time.perf_counter() - t0
        t = time.perf_counter()
        client = cluster.client
        paper = client.submit(paper_case_task, plant, config, laws, study.periods).result()
        budget = paper[BUDGET_LAW]['rms_force']
        if paper[BUDGET_LAW]['diverged']:
            raise ValueError(f'{BUDGET_LAW} diverged on the paper case: no force budget')
        to_match = [law for law in laws if MAIN_GAINS.get(law) and MAIN_GAINS[law].matched]
        futures = {law: client.submit(match_gain, plant, config, law, MAIN_GAINS[law], budget,
                                      study.periods, study.match_rtol, pure=False)
                   for law in to_match}
        matched = {law: f.result() for law, f in futures.items()}
        phases['search_seconds'] = time.perf_counter() - t
        combos = _robustness_combos(laws, config, study.levels, matched)
        t = time.perf_counter()
        robust = run_batches(cluster, _robustness_task, (plant, config, tuple(combos), study),
                             batches(n, setup.batch_size or COMPARE_BATCH), setup.out,
                             'compare', setup.resume, not setup.quiet, 'scenario')
        phases['robustness_seconds'] = time.perf_counter() - t
        points, info = ([], []) if not study.pareto_points else _pareto_points(
            laws, config, study, matched)
        t = time.perf_counter()
        per_task = max(1, -(-(setup.batch_size or COMPARE_BATCH) // study.pareto_scenarios))
        pareto = (run_batches(cluster, _pareto_task, (plant, config, tuple(points), study),
                              batches(len(points), per_task), setup.out, 'pareto',
                              setup.resume, not setup.quiet, 'point') if points else None)
        phases['pareto_seconds'] = time.perf_counter() - t
    wall = time.perf_counter() - t0
    rows = _table_rows(robust.paths, combos, n, laws, study.levels, matched)
    if pareto is not None:
        table = np.concatenate([np.load(p) for p in pareto.paths])
        for entry, row in zip(info, table):
            entry.update(zip(PARETO_COLUMNS[1:], (float(v) for v in row[1:])))
    summary = {
        'scenarios': n, 'periods': study.periods, 'seed': study.seed, 'laws': laws,
        'levels': [float(v) for v in study.levels], 'gamma_range': list(study.gamma_range),
        'x0_range': list(study.x0_range), 'random_block': RANDOM_BLOCK,
        'estimates': {'alpha2_hat': config.alpha2_hat, 'alpha3_hat': config.alpha3_hat},
        'theorem_laws': list(THEOREM_LAWS), 'match_rtol': study.match_rtol,
        'budget': {'law': BUDGET_LAW, 'lambda': config.lam, 'rms_force': budget,
                   'scenario': 'the paper case (the parameter file)'},
        'paper_case': paper, 'matched': matched,
        'main_gains': {law: None if g is None else {'param': g.param, 'range': [g.low, g.high],
                                                    'matched': g.matched,
                                                    'coupled': list(g.coupled)}
                       for law, g in MAIN_GAINS.items() if law in laws},
        'table': rows, 'run_columns': list(RUN_COLUMNS),
        'pareto': {'scenarios': study.pareto_scenarios, 'level': study.pareto_level,
                   'points': info}}
    write_outputs(setup.out, summary, rows, robust.paths, combos)
    runs = n * len(combos) + len(points) * study.pareto_scenarios
    run = write_run(setup, 'compare_laws', BatchRun(robust.paths, robust.compute_seconds, wall),
                    runs, extra={'phases': phases, 'robustness_runs': n * len(combos),
                                 'pareto_runs': len(points) * study.pareto_scenarios,
                                 'pareto_compute_seconds': pareto and pareto.compute_seconds})
    return (markdown(summary, rows) + f"\ncompare_laws: {runs} runs in {run['wall_seconds']:.1f}"
            f" s (robustness {phases['robustness_seconds']:.1f} s, Pareto "
            f"{phases['pareto_seconds']:.1f} s)\n  wrote {setup.out}/compare_laws.md, "
            'compare_laws.csv, summary.json, pareto.png, robustness.png, run.json')


def write_outputs(out: str, summary: dict, rows: List[dict], paths: Sequence[str],
                  combos: Sequence[Combo]) -> None:
    """Write compare_laws.md, compare_laws.csv, summary.json and the figures into ``out``."""
    with open(os.path.join(out, 'compare_laws.md'), 'w', encoding='utf-8') as f:
        f.write(markdown(summary, rows))
    write_table(os.path.join(out, 'compare_laws.csv'), rows)
    with open(os.path.join(out, 'summary.json'), 'w', encoding='utf-8') as f:
        json.dump(_no_nan(summary), f, indent=2)
        f.write('\n')
    if summary['pareto']['points']:
        comparison_figures.pareto_figure(out, summary)
    comparison_figures.robustness_figure(out, summary, paths, combos)


def _no_nan(value):
    """Return ``value`` with every NaN float as None (an infinite max |e| stays Infinity)."""
    if isinstance(value, dict):
        return {k: _no_nan(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_no_nan(v) for v in value]
    return None if isinstance(value, float) and value != value else value


__all__ = ['COMPARE_BATCH', 'RUN_COLUMNS', 'UNIT_DRAWN', 'check_study', 'compare_laws',
           'draw_unit', 'plant_parameters', 'run_combos']
