"""Diverged runs in the Monte Carlo figures and in its check against the scalar core."""

import math

import numpy as np

from fuzzy_fl_controller.core.controller import law_names
from truss_studies.sweep import figures, monte_carlo
from truss_studies.sweep.options import MonteCarloStudy
from truss_studies.sweep.table import COLUMNS


def _table(n: int, modes, diverged_rows) -> np.ndarray:
    """Return n scenarios x modes of made-up rows; ``diverged_rows`` diverged (inf error)."""
    rng = np.random.default_rng(0)
    table = np.zeros((n * len(modes), len(COLUMNS)))
    c = {k: i for i, k in enumerate(COLUMNS)}
    table[:, c['scenario']] = np.repeat(np.arange(n), len(modes))
    table[:, c['mode']] = np.tile([law_names().index(m) for m in modes], n)
    for k in ('max_abs_error', 'rms_error', 'rms_force', 'max_abs_force', 'bound_x'):
        table[:, c[k]] = rng.uniform(1e-4, 1e-2, len(table))
    table[:, c['diverged_tau']] = np.nan
    table[diverged_rows, c['diverged']] = 1.0
    table[diverged_rows, c['max_abs_error']] = np.inf
    table[diverged_rows, c['diverged_tau']] = 0.07
    return table


def test_the_figures_count_diverged_runs_and_draw_the_others(tmp_path, monkeypatch):
    modes = ('fl', 'fuzzy')
    path = tmp_path / 'batch.npy'
    np.save(path, _table(4, modes, [1, 2, 3]))        # fuzzy of plant 0, both of plant 1
    drawn = {}
    monkeypatch.setattr(figures, 'save_figure',
                        lambda fig, out, dpi: drawn.__setitem__(out.rsplit('/', 1)[1], fig))
    study = MonteCarloStudy(scenarios=4, periods=2.0, modes=modes)
    figures.histograms_figure(str(tmp_path), study, [str(path)],
                              np.tile([law_names().index(m) for m in modes], 4))
    figures.theorem_figure(str(tmp_path), study, [str(path)])
    for ax in drawn['montecarlo.png'].axes:
        assert [t.get_text() for t in ax.get_legend().get_texts()] == \
            ['fl (1 diverged)', 'fuzzy (2 diverged)']
        for patch in ax.patches:               # every bin of every histogram finite
            assert np.isfinite(patch.get_path().vertices).all()
    assert '3 runs diverged' in drawn['theorem.png'].axes[0].get_title()


def test_the_scalar_check_compares_infinities_and_missing_taus_exactly():
    deviation = monte_carlo._deviation
    assert deviation(math.inf, math.inf) == 0.0 and deviation(math.nan, None) == 0.0
    assert deviation(0.07, 0.07) == 0.0 and deviation(1.0, True) == 0.0
    assert deviation(math.nan, 0.07) == math.inf and deviation(0.07, None) == math.inf
    assert deviation(math.inf, 3.0) == math.inf and deviation(0.5, 0.25) == 0.25
