"""scripts/simulate: a run that diverges is a result; one too large for memory is refused.

A law whose force is not finite gets the safe command (zero force) at those samples, as over
ROS, and simulate says how many.
"""

import json
import math

import numpy as np

from truss_plant.core.model import PlantConfig
from truss_studies.tools import simulate

H = PlantConfig.from_dict({}).step_size


def test_diverged_runs_are_results_and_impossible_sizes_are_refused(tmp_path, capsys):
    out = tmp_path / 'far'
    assert simulate.main(['--set', 'truss_plant.initial_state=[5.0, 0.0]', '--periods', '2',
                          '--out', str(out)]) == 0
    err = capsys.readouterr().err
    assert 'simulate: the run diverged at tau = 0.00628318531 (step 1)' in err, err
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['diverged'] is True and metrics['diverged_tau'] == H, metrics
    assert metrics['max_abs_error'] == math.inf and metrics['theorem_holds'] is False
    assert not any(isinstance(v, float) and math.isnan(v) for v in metrics.values())
    rows = np.loadtxt(out / 'trajectory.csv', delimiter=',', skiprows=1, ndmin=2)
    assert rows.shape == (1, 4) and rows[0, 0] == 0.0, rows     # the state before
    out = tmp_path / 'gain'          # lambda = 1e308: k0 = inf, the force NaN or inf
    assert simulate.main(['--set', 'fuzzy_fl_controller.lambda=1e308', '--periods', '2',
                          '--out', str(out)]) == 0
    assert capsys.readouterr().err == (
        'simulate: warning: 800 control samples got the safe command (zero force): '
        "the law's force was not finite (force_non_finite)\n")
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['diverged'] is False and metrics['max_abs_force'] == 0.0, metrics
    assert math.isfinite(metrics['max_abs_error'])
    big = tmp_path / 'big'
    assert simulate.main(['--periods', '1e9', '--out', str(big)]) == 2
    err = capsys.readouterr().err
    assert err.startswith('simulate: error: the trajectory of 1e+09 periods (2000000000000 '
                          'plant steps) needs 72.8 TiB of memory; this machine has '), err
    assert 'Traceback' not in err and not big.exists()
