"""The tables of a law comparison: its runs, and per law, level and gains the figures.

The runs of the batch files (RUN_COLUMNS, read a column at a time by :func:`run_column`);
:func:`run_stats` reduces the runs of one law (quantiles of max |e| with a diverged run's
inf kept, rates, force quantiles); :func:`write_table` writes the rows as compare_laws.csv
(TABLE_COLUMNS) and :func:`markdown` as compare_laws.md.
"""

import csv
import math
from typing import Dict, List, Mapping, Optional, Sequence

import numpy as np

from fuzzy_fl_controller.core.metrics import DIVERGENCE_KEYS, METRIC_KEYS, THEOREM_KEYS

# a run of the batch files: its scenario, its combination (level, defaults 0 or matched 1,
# the law's index in law_names(), its main gain or NaN), the plant drawn and the metrics
RUN_COLUMNS = (('scenario', 'combo', 'level', 'matched', 'law', 'gain', 'alpha2', 'alpha3',
                'gamma', 'x0') + METRIC_KEYS + DIVERGENCE_KEYS + THEOREM_KEYS)
TABLE_COLUMNS = ('level', 'gains', 'law', 'gain_param', 'gain', 'runs', 'divergence_rate',
                 'max_abs_error_median', 'max_abs_error_p95', 'max_abs_error_max',
                 'snap_through_rate', 'extra_snap_through_rate', 'rms_force_median',
                 'rms_force_p95', 'max_abs_force_median', 'max_abs_force_p95',
                 'theorem_holds_rate', 'note')


def run_column(paths: Sequence[str], name: str) -> np.ndarray:
    """Return column ``name`` (RUN_COLUMNS) of the batch files ``paths``, in their order."""
    i = RUN_COLUMNS.index(name)
    return np.concatenate([np.load(p)[:, i].copy() for p in paths])


def quantile(values: np.ndarray, q: float) -> float:
    """Return the empirical q-quantile of ``values`` (NaN if none).

    numpy's 'inverted_cdf': the smallest value that at least a fraction q of the runs do
    not exceed; no interpolation, so an inf (a diverged run) counts as a value and is never
    mixed with a finite one.
    """
    return float(np.quantile(values, q, method='inverted_cdf')) if len(values) else math.nan


def run_stats(m: Mapping[str, np.ndarray], x0: np.ndarray, theorem: bool) -> Dict[str, object]:
    """Reduce the runs ``m`` (metric arrays, one entry per run) of one law.

    Parameters
    ----------
    m : mapping
        ``max_abs_error``, ``rms_force``, ``max_abs_force``, ``snap_through_count``,
        ``diverged`` and, with ``theorem``, ``theorem_holds``.
    x0 : ndarray
        Each run's initial displacement x(0).
    theorem : bool
        Whether Theorem 1 applies to the law (``theorem_holds_rate``, else None).

    Returns
    -------
    dict
        ``runs``; ``divergence_rate``; median, p95 (:func:`quantile`) and max of max |e|
        over every run, a diverged one at inf; ``snap_through_rate`` (runs with a
        snap-through) and ``extra_snap_through_rate`` (runs with more sign changes of x than
        the start forces: one from x(0) < 0, none from x(0) > 0); median and p95 of the rms
        and of the max |force| over the runs that did not diverge (NaN if none);
        ``theorem_holds_rate`` over every run (a diverged run does not hold).
    """
    diverged = np.asarray(m['diverged']) != 0
    error = np.where(diverged, math.inf, np.asarray(m['max_abs_error'], dtype=float))
    snaps = np.asarray(m['snap_through_count'])
    kept = ~diverged
    out = {'runs': int(len(error)), 'divergence_rate': float(np.mean(diverged)),
           'max_abs_error_median': quantile(error, 0.5),
           'max_abs_error_p95': quantile(error, 0.95),
           'max_abs_error_max': float(np.max(error)),
           'snap_through_rate': float(np.mean(snaps != 0)),
           'extra_snap_through_rate': float(np.mean(snaps > (np.asarray(x0) < 0)))}
    for key in ('rms_force', 'max_abs_force'):
        values = np.asarray(m[key], dtype=float)[kept]
        out[f'{key}_median'] = quantile(values, 0.5)
        out[f'{key}_p95'] = quantile(values, 0.95)
    out['theorem_holds_rate'] = (float(np.mean(np.asarray(m['theorem_holds']) != 0))
                                 if theorem else None)
    return out


def _cell(value) -> str:
    """Return a CSV cell: '' for None, every bit of a float (``repr``), else ``str``."""
    if value is None:
        return ''
    if isinstance(value, float):
        return repr(value)
    return str(value)


def write_table(path: str, rows: Sequence[Mapping[str, object]]) -> None:
    """Write the rows (dicts by TABLE_COLUMNS) to the CSV file ``path``."""
    with open(path, 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        w.writerow(TABLE_COLUMNS)
        for row in rows:
            w.writerow([_cell(row.get(k)) for k in TABLE_COLUMNS])


def _g(value: Optional[float], digits: int = 3) -> str:
    """Return a number of the Markdown table ('—' for None or NaN, 'inf' kept)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return '—'
    return f'{value:.{digits}g}'


def _pct(value: Optional[float]) -> str:
    return '—' if value is None else f'{100 * value:.1f} %'


def _table(rows: Sequence[Mapping[str, object]]) -> List[str]:
    lines = ['| law | gain | runs | diverged | max\\|e\\| median / p95 / max | snap-through '
             '(extra) | rms force median / p95 | max \\|force\\| median / p95 | Theorem 1 '
             'holds | note |', '|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        gain = '—' if r['gain'] is None else f"{r['gain_param']} = {_g(r['gain'], 4)}"
        if not r['runs']:
            lines.append(f"| {r['law']} | {gain} | 0 | | | | | | | {r['note']} |")
            continue
        lines.append(
            f"| {r['law']} | {gain} | {r['runs']} | {_pct(r['divergence_rate'])} | "
            f"{_g(r['max_abs_error_median'])} / {_g(r['max_abs_error_p95'])} / "
            f"{_g(r['max_abs_error_max'])} | {_pct(r['snap_through_rate'])} "
            f"({_pct(r['extra_snap_through_rate'])}) | {_g(r['rms_force_median'])} / "
            f"{_g(r['rms_force_p95'])} | {_g(r['max_abs_force_median'])} / "
            f"{_g(r['max_abs_force_p95'])} | "
            f"{'' if r['theorem_holds_rate'] is None else _pct(r['theorem_holds_rate'])} | "
            f"{r['note']} |")
    return lines


def markdown(summary: dict, rows: Sequence[Mapping[str, object]]) -> str:
    """Return compare_laws.md: the set, the budget and the matched gains, one table per pass."""
    s = summary
    lo, hi = s['gamma_range']
    x_lo, x_hi = s['x0_range']
    b = s['budget']
    lines = [f"# Control laws on {s['scenarios']} random scenarios", '',
             f"Each law runs every scenario for {s['periods']:g} forcing periods: alpha2, "
             f"alpha3 of the plant uniform within +-level of the controller's estimates "
             f"({s['estimates']['alpha2_hat']:g}, {s['estimates']['alpha3_hat']:g}), gamma "
             f"uniform in [{lo:g}, {hi:g}], x(0) uniform in [{x_lo:g}, {x_hi:g}], x'(0) = 0; "
             f"seed {s['seed']}. max |e| over the last half (inf for a diverged run, counted "
             'in the quantiles, which are empirical: no interpolation); forces over the runs '
             'that did not diverge; snap-through: runs with a sign change of x, (extra): '
             'more than the start forces (one from x(0) < 0). Theorem 1: '
             f"{', '.join(s['theorem_laws'])} only.", '',
             f"Force budget: the rms force of {b['law']} (lambda = {b['lambda']:g}) on the "
             f"paper case, {b['rms_force']:.6g}; each matched law's main gain was searched on "
             f"the paper case to within {100 * s['match_rtol']:g} % of it (summary.json: the "
             'search trace).', '',
             '| law (paper case, defaults) | max \\|e\\| | rms force | max \\|force\\| | '
             'snap-throughs | diverged |', '|---|---|---|---|---|---|']
    for law, m in s['paper_case'].items():
        lines.append(f"| {law} | {_g(m['max_abs_error'])} | {_g(m['rms_force'])} | "
                     f"{_g(m['max_abs_force'])} | {m['snap_through_count']} | "
                     f"{'yes' if m['diverged'] else 'no'} |")
    lines += ['',
              '| law | main gain | default | matched | rms force (paper case) | max \\|e\\| '
              '(paper case) | other roots | note |', '|---|---|---|---|---|---|---|---|']
    for law, m in s['matched'].items():
        others = ', '.join(_g(r['gain'], 4) if r['reached'] else
                           f"jump at {_g(r['bracket'][0], 4)}" for r in m['roots']
                           if r['gain'] != m['gain'])
        lines.append(f"| {law} | {m['param']} | {_g(m['default'], 4)} | {_g(m['gain'], 4)} | "
                     f"{_g(m['rms_force'], 6)} | {_g(m['max_abs_error'])} | {others} | "
                     f"{m['reason'] or ''} |")
    for level in s['levels']:
        for gains, title in (('default', "each law's defaults"),
                             ('matched', "main gain matched to the force budget")):
            chosen = [r for r in rows if r['level'] == level and r['gains'] == gains]
            if chosen:
                lines += ['', f'## +-{100 * level:g} %, {title}', '']
                if gains == 'matched':
                    lines += ['off and fl are not matched (fl sets the budget): their rows are '
                              'those of the defaults.', '']
                lines += _table(chosen)
    return '\n'.join(lines) + '\n'
