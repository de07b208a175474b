"""scripts/compare-laws: the draw, the figures of diverged runs, the matched gains, the command."""

import csv
import json
import math

import numpy as np
import pytest

from fuzzy_fl_controller.core.controller import law_names
from truss_studies.scenario import load_scenario
from truss_studies.sweep import comparison, law_gains
from truss_studies.sweep.comparison_table import TABLE_COLUMNS, run_stats
from truss_studies.sweep.law_gains import MAIN_GAINS, MainGain
from truss_studies.tools import compare_laws as tool

SMALL = ['--scenarios', '20', '--pareto-scenarios', '10', '--pareto-points', '3',
         '--periods', '2', '--quiet']
RANGES = ((0.01, 0.05), (-1.0, 1.0))


@pytest.fixture(scope='module')
def paper():
    """Return the paper case: (plant config, controller config)."""
    plant, controller, _ = load_scenario(None, [])
    return plant, controller.config


def test_the_draw_depends_on_the_seed_and_the_scenario_only(paper):
    whole = comparison.draw_unit(7, slice(0, 2500), *RANGES)
    parts = [comparison.draw_unit(7, p, *RANGES) for p in
             (slice(0, 3), slice(3, 999), slice(999, 1001), slice(1001, 2500))]
    for k in comparison.UNIT_DRAWN:
        assert np.array_equal(np.concatenate([p[k] for p in parts]), whole[k]), k
        assert np.array_equal(comparison.draw_unit(7, slice(0, 10), *RANGES)[k], whole[k][:10])
    assert not np.array_equal(comparison.draw_unit(8, slice(0, 10), *RANGES)['x0'],
                              whole['x0'][:10])
    assert whole['gamma'].min() >= 0.01 and whole['gamma'].max() < 0.05
    assert whole['x0'].min() < -0.9 and whole['x0'].max() > 0.9       # both wells
    _, config = paper
    at20, at40 = (comparison.plant_parameters(config, whole, f) for f in (0.2, 0.4))
    for k, hat in (('alpha2', config.alpha2_hat), ('alpha3', config.alpha3_hat)):
        assert np.all(np.abs(at20[k] / hat - 1.0) <= 0.2)
        # the levels share their scenarios: the +-40 % plants are the +-20 % ones stretched
        assert at40[k] / hat - 1.0 == pytest.approx(2.0 * (at20[k] / hat - 1.0), abs=1e-12)


def test_a_diverged_run_is_inf_in_the_quantiles_and_counts_in_the_rate():
    m = {'max_abs_error': np.r_[np.arange(1.0, 10.0) / 10, 0.05],   # the last one diverged
         'diverged': np.r_[np.zeros(9), 1.0], 'snap_through_count': np.r_[np.zeros(9), 3],
         'rms_force': np.r_[np.full(9, 0.02), 99.0], 'max_abs_force': np.full(10, 0.1),
         'theorem_holds': np.r_[np.ones(9), 0.0]}
    s = run_stats(m, np.full(10, 0.5), theorem=True)
    assert s['divergence_rate'] == 0.1 and s['runs'] == 10
    assert s['max_abs_error_median'] == 0.5        # the 5th of 10 values, no interpolation
    assert s['max_abs_error_p95'] == math.inf and s['max_abs_error_max'] == math.inf
    assert s['rms_force_p95'] == 0.02              # forces: the runs that did not diverge
    assert s['theorem_holds_rate'] == 0.9 and s['snap_through_rate'] == 0.1
    assert run_stats(m, np.full(10, 0.5), theorem=False)['theorem_holds_rate'] is None


def test_a_run_the_engine_lets_diverge_is_inf_in_the_figures(paper):
    plant, config = paper
    draws = {'u_alpha2': np.array([0.0, 0.5, -0.5]), 'u_alpha3': np.array([0.0, 0.5, -0.5]),
             'gamma': np.array([0.02, 0.05, 0.01]), 'x0': np.full(3, 2.03)}
    combos = [(0.2, 0, 'off', math.nan, ()), (0.2, 0, 'fl', 0.6, ())]
    metrics, _ = comparison.run_combos(plant, config, draws, combos, 2.0)
    assert list(metrics['diverged']) == [False, False, False, True, False, False]
    fl = run_stats({k: v[1::2] for k, v in metrics.items()}, draws['x0'], theorem=True)
    assert fl['divergence_rate'] == pytest.approx(1 / 3)
    assert fl['max_abs_error_p95'] == math.inf and math.isfinite(fl['max_abs_error_median'])
    # x(0) = 2.03 > 0: a snap-through is one more than the start forces
    assert fl['extra_snap_through_rate'] == fl['snap_through_rate']


def test_the_matched_gain_meets_the_budget_within_its_tolerance(paper):
    plant, config = paper
    periods = 4.0
    budget = law_gains.paper_case_task(plant, config, [], periods)['fl']['rms_force']
    for law in ('fuzzy', 'adaptive'):
        m = law_gains.match_gain(plant, config, law, MAIN_GAINS[law], budget, periods, 1e-3)
        assert m['reached'], m['reason']
        assert abs(m['rms_force'] / budget - 1.0) <= 1e-3
        again = law_gains.paper_runs(plant, config, law, {'lam': np.array([m['gain']])}, 1,
                                     periods).metrics['rms_force'][0]
        assert again == m['rms_force']
        reached = [r['gain'] for r in m['roots'] if r['reached']]
        assert m['gain'] == min(reached, key=lambda g: abs(math.log(g / 0.6)))
        assert {p['stage'] for p in m['trace']} <= {'scan', 'bisect'}
        assert len([p for p in m['trace'] if p['stage'] == 'scan']) >= law_gains.SCAN_POINTS
    far = law_gains.match_gain(plant, config, 'fuzzy', MAIN_GAINS['fuzzy'], 100 * budget,
                               periods, 1e-3)
    assert not far['reached'] and far['gain'] is None and 'outside' in far['reason']


def test_the_main_gain_table_knows_the_laws_to_come(paper, monkeypatch):
    _, config = paper
    assert {'smc', 'pid', 'fuzzy_smc'} <= set(MAIN_GAINS)
    assert MAIN_GAINS['pid'].overrides(0.36) == pytest.approx({'pid.kp': 0.36, 'pid.kd': 1.2})
    assert not MAIN_GAINS['fl'].matched and MAIN_GAINS['off'] is None
    assert law_gains.default_laws() == [law for law in MAIN_GAINS if law in law_names()]
    assert law_gains.resolve_laws([], config) == law_gains.default_laws()
    monkeypatch.setitem(MAIN_GAINS, 'fuzzy', MainGain('fuzzy.nosuch', 'k', 0.1, 1.0))
    with pytest.raises(ValueError, match="fuzzy.nosuch of law 'fuzzy'"):
        law_gains.resolve_laws(['fuzzy'], config)
    from dataclasses import replace
    zero = replace(config, law_values={**config.law_values, 'pid.kp': 0.0})   # k_p >= 0 is valid
    with pytest.raises(ValueError, match="main gain pid.kp of law 'pid' is 0: .* must be > 0"):
        law_gains.resolve_laws(['pid'], zero)


@pytest.mark.parametrize('args,message', [
    (['--laws', 'fl', 'nosuch_law'], "law 'nosuch_law' is not registered (registered: "
     + ', '.join(law_names()) + ')'),
    (['--laws', 'fl', 'fl'], 'a law is named twice'),
    (['--levels', '0.2', '1.5'], 'a level of 1.5 is not in [0, 1)'),
    (['--levels', '0.2', '0.2'], 'each once'),
    (['--pareto-points', '1'], '--pareto-points must be 0 (no Pareto sweep) or at least 2'),
    (['--gamma-range', '0.05', '0.01'], '--gamma-range'),
])
def test_the_command_refuses_a_law_or_an_option_with_one_message(tmp_path, capsys, args,
                                                                 message):
    out = tmp_path / 'out'
    assert tool.main(args + ['--workers', '1', '--out', str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('compare_laws: error: '), err
    assert message in err[0]
    assert not out.exists()                         # refused before anything ran


def _read_csv(path):
    with open(path, newline='') as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def test_the_outputs_are_the_same_bits_for_any_workers_and_batch_size(tmp_path, capsys):
    one, two = tmp_path / 'one', tmp_path / 'two'
    assert tool.main(SMALL + ['--workers', '2', '--out', str(one)]) == 0
    assert tool.main(SMALL + ['--workers', '1', '--batch-size', '7', '--out', str(two)]) == 0
    printed = capsys.readouterr().out
    assert '# Control laws on 20 random scenarios' in printed and 'wrote' in printed
    for name in ('compare_laws.csv', 'compare_laws.md', 'summary.json'):
        assert (one / name).read_bytes() == (two / name).read_bytes(), name
    for name in ('pareto.png', 'robustness.png', 'run.json'):
        assert (one / name).stat().st_size > 0, name
    header, rows = _read_csv(one / 'compare_laws.csv')
    assert tuple(header) == TABLE_COLUMNS
    laws = law_gains.default_laws()
    matched = [law for law in laws if MAIN_GAINS[law] and MAIN_GAINS[law].matched]
    assert len(rows) == 2 * (len(laws) + len(matched))
    by = {(r[0], r[1], r[2]): dict(zip(header, r)) for r in rows}
    assert set(by) == {(lv, g, law) for lv in ('0.2', '0.4') for g, group in
                       (('default', laws), ('matched', matched)) for law in group}
    for (_, _, law), r in by.items():
        assert (r['theorem_holds_rate'] == '') == (law not in law_gains.THEOREM_LAWS)
        assert r['runs'] == '20' or r['note'].startswith('not matched: ')
    summary = json.loads((one / 'summary.json').read_text())
    assert summary['budget']['law'] == 'fl' and summary['budget']['rms_force'] > 0
    for law in matched:
        m = summary['matched'][law]
        assert m['trace'] and (not m['reached'] or
                               abs(m['rms_force'] / summary['budget']['rms_force'] - 1) <= 1e-3)
    points = summary['pareto']['points']
    assert {p['law'] for p in points} == set(laws) and all(p['runs'] == 10 for p in points)
    assert any('paper' in p['kinds'] for p in points if p['law'] == 'fuzzy')
    run = json.loads((one / 'run.json').read_text())
    assert run['command'] == 'compare_laws'
    assert run['robustness_runs'] == sum(int(r['runs']) for r in by.values())
    assert set(run['phases']) == {'cluster_start_seconds', 'search_seconds',
                                  'robustness_seconds', 'pareto_seconds'}


def test_the_pareto_figure_puts_inf_on_the_top_edge_and_counts_what_it_leaves_out(
        tmp_path, monkeypatch):
    from truss_studies.sweep import comparison_figures
    drawn = {}
    monkeypatch.setattr(comparison_figures, 'save_figure',
                        lambda fig, out, dpi: drawn.__setitem__('fig', fig))

    def point(law, gain, error, force, kinds=('grid',)):
        return {'law': law, 'gain': gain, 'kinds': list(kinds), 'max_abs_error_p95': error,
                'rms_force_median': force}
    summary = {'laws': ['off', 'fl'], 'periods': 2.0,
               'main_gains': {'off': None, 'fl': {'param': 'lambda'}},
               'pareto': {'scenarios': 10, 'level': 0.2, 'points': [
                   point('off', None, 1.4, 0.0, ['default']),
                   point('fl', 0.1, math.inf, 0.02), point('fl', 0.6, 0.03, 0.015, ['default']),
                   point('fl', 5.0, 0.5, math.nan)]}}
    comparison_figures.pareto_figure(str(tmp_path), summary)
    ax = drawn['fig'].axes[0]
    assert '1 points with p95 = inf' in ax.get_title() and '1 left out' in ax.get_title()
    ys = [y for line in ax.lines for y in line.get_ydata()]
    assert all(math.isfinite(y) for y in ys) and max(ys) == pytest.approx(2 * 1.4)
