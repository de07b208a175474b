"""The sweeps (Monte Carlo, gamma sweeps, Lyapunov map) as their command line runs them."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from fuzzy_fl_controller.core import batch
from fuzzy_fl_controller.core.metrics import DIVERGENCE_KEYS, METRIC_KEYS, THEOREM_KEYS
from truss_plant.core import chaos
from truss_plant.core.model import PlantConfig
from truss_studies.sweep import batches
from truss_studies.tools import sweep

TOL = 1e-9
PLANT = PlantConfig.from_dict({})


def _read_csv(path):
    with open(path, newline='') as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def test_sweep_montecarlo_command_line(tmp_path):
    """Monte Carlo from x(0) = 2.03, at the edge of RK4's reach: 3 of the 8 plants diverge.

    The diverged runs are counted (CSV, summary, figures) and kept out of the figures of the
    others; the scalar core, rerun on every row, agrees with the batch engine on them too.
    """
    out = tmp_path / 'mc'
    proc = subprocess.run(
        [sys.executable, '-m', 'truss_studies.tools.sweep', 'montecarlo',
         '--scenarios', '8', '--periods', '2', '--workers', '2', '--seed', '3', '--check', '24',
         '--gamma-spread', '0.1', '--set', 'truss_plant.initial_state=[2.03, 0.0]',
         '--out', str(out)],
        capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    header, rows = _read_csv(out / 'montecarlo.csv')
    assert header == (['scenario', 'mode', 'alpha2', 'alpha3', 'gamma', 'xi'] + list(METRIC_KEYS)
                      + list(DIVERGENCE_KEYS) + list(THEOREM_KEYS))
    diverged = [r[header.index('diverged')] == '1' for r in rows]
    assert sum(diverged) == 9 and not all(diverged)
    assert all(float(r[header.index('max_abs_error')]) == float('inf') for r, d in
               zip(rows, diverged) if d)
    assert len(rows) == 8 * 3
    assert sorted({r[1] for r in rows}) == ['adaptive', 'fl', 'fuzzy']
    assert [int(r[0]) for r in rows] == [i for i in range(8) for _ in range(3)]
    alpha2 = np.array([float(r[2]) for r in rows[::3]])
    assert np.all((alpha2 >= 0.8 * 124) & (alpha2 <= 1.2 * 124)) and len(set(alpha2)) == 8
    assert len({r[4] for r in rows[::3]}) == 8      # gamma spread applied
    assert (out / 'montecarlo.png').stat().st_size > 0
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['runs'] == 24 and summary['runs_diverged'] == 9
    assert sum(m['runs_diverged'] for m in summary['per_mode'].values()) == 9
    for m in summary['per_mode'].values():    # the figures of the runs that did not diverge
        assert np.isfinite(m['max_abs_error']['max']) and np.isfinite(m['rms_error']['p95'])
    assert len(summary['check']['rows']) == 24
    assert summary['check']['max_abs_deviation_all'] <= TOL
    assert summary['check']['max_abs_deviation']['diverged_tau'] == 0.0
    assert '| runs diverged |' in proc.stdout
    assert set(summary['theorem']['per_mode']) == {'fl', 'fuzzy', 'adaptive'}
    assert set(summary['theorem']['corollary_against_fl']) == {'fuzzy', 'adaptive'}
    assert (out / 'theorem.png').stat().st_size > 0
    assert 'scalar check' in proc.stdout and 'montecarlo: 8 scenarios' in proc.stdout
    assert 'scenario' in proc.stderr                # the progress bar goes to stderr
    assert 'dashboard http://127.0.0.1:' in proc.stderr


@pytest.mark.parametrize('command,csv_name,columns', [
    ('bifurcation', 'bifurcation.csv', ['gamma', 'period', 'x', 'x_dot']),
    ('lyapunov', 'lyapunov.csv', ['gamma', 'lle']),
])
def test_sweep_gamma_commands(tmp_path, capsys, command, csv_name, columns):
    """Sweep gamma = 0.01, 1e5, 2e5: the truss diverges under the two large ones, counted."""
    out = tmp_path / command
    assert sweep.main([command, '--gamma-min', '0.01', '--gamma-max', '2e5', '--points', '3',
                       '--transient', '1', '--periods', '2', '--workers', '1', '--quiet',
                       '--out', str(out)]) == 0
    header, rows = _read_csv(out / csv_name)
    assert header == columns
    assert len(rows) == (3 * 2 if command == 'bifurcation' else 3)
    assert [float(r[0]) for r in rows][::2 if command == 'bifurcation' else 1] == \
        pytest.approx([0.01, 1e5, 2e5])
    assert (out / csv_name.replace('.csv', '.png')).stat().st_size > 0
    printed = capsys.readouterr().out
    assert command in printed
    assert ('diverged: 2' if command == 'bifurcation' else 'diverged (no exponent): 2') \
        in printed, printed


def test_sweep_lyapunov_map_over_gamma_and_xi(tmp_path, capsys):
    out = tmp_path / 'map'
    assert sweep.main(['lyapunov', '--gamma-min', '0.01', '--gamma-max', '0.05', '--points', '2',
                       '--xi-points', '3', '--transient', '1', '--periods', '1',
                       '--workers', '1', '--quiet', '--out', str(out)]) == 0
    header, rows = _read_csv(out / 'lyapunov.csv')
    assert header == ['gamma', 'xi', 'lle'] and len(rows) == 6
    assert [float(r[1]) for r in rows[:3]] == pytest.approx([0.01, 0.055, 0.1])
    plants = batch.PlantBatch.from_config(PLANT, gamma=[0.05], xi=[0.055])
    lle = chaos.largest_lyapunov_batch(plants, periods=1, transient_periods=1)
    assert float(rows[4][2]) == lle[0]          # the same scenario alone: the same bits
    assert (out / 'lyapunov.png').stat().st_size > 0
    assert '6 points' in capsys.readouterr().out


def test_batches_cover_every_index_once_in_whole_units():
    for total, size, unit in ((1, 5, 1), (7, 2, 1), (10000, 3000, 1000), (30001, 10000, 1000)):
        parts = batches(total, size, unit)
        assert all(p.start % unit == 0 for p in parts)
        assert np.array_equal(np.concatenate([np.arange(total)[p] for p in parts]),
                              np.arange(total))


def test_run_json_times_only_the_batches_this_run_computed(tmp_path, capsys):
    args = ['bifurcation', '--gamma-min', '0.01', '--gamma-max', '0.05', '--points', '2',
            '--transient', '1', '--periods', '2', '--workers', '1', '--quiet']
    first = tmp_path / 'first'
    assert sweep.main(args + ['--out', str(first)]) == 0
    assert json.loads((first / 'run.json').read_text())['compute_seconds'] > 0
    csv_before = (first / 'bifurcation.csv').read_bytes()
    # the same process, every batch on disk: nothing computed, no time of the earlier run
    assert sweep.main(args + ['--resume', '--out', str(first)]) == 0
    resumed = json.loads((first / 'run.json').read_text())
    assert resumed['compute_seconds'] is None and resumed['resume'] is True
    assert (first / 'bifurcation.csv').read_bytes() == csv_before
    capsys.readouterr()
