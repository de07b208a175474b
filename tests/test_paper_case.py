"""Acceptance: the paper's case over 40 forcing periods against the reference numbers."""

import math
import os

import numpy as np
import pytest

from fuzzy_fl_controller.core.closed_loop import lumped_disturbance, simulate
from fuzzy_fl_controller.core.control_law import gains
from fuzzy_fl_controller.core.metrics import compute_metrics, snap_through_count
from truss_studies.scenario import load_scenario

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER_YAML = os.path.join(ROOT, 'config', 'paper.yaml')

# mode: (max_abs_error, rms_error, mean_error), relative tolerance
REFERENCE = {
    'fl': ((3.790e-2, 2.231e-2, -9.83e-3), 0.01),
    'fuzzy': ((2.930e-3, 1.702e-3, -8.21e-4), 0.01),
    'adaptive': ((7.30e-4, 4.21e-4, -1.18e-4), 0.02),
}


@pytest.fixture(scope='module')
def runs():
    result = {}
    for mode in ('off', 'fl', 'fuzzy', 'adaptive'):
        plant, controller, _ = load_scenario(PAPER_YAML, [f"fuzzy_fl_controller.mode='{mode}'"])
        traj = simulate(plant, controller, 40)
        result[mode] = (plant, controller, traj,
                        compute_metrics(traj.x, traj.force, controller.config.x_desired[0]))
    return result


def test_run_covers_40_periods_at_the_paper_rates(runs):
    plant, _, traj, _ = runs['fuzzy']
    assert len(traj.tau) == 80000                       # 2000 plant steps per period
    assert traj.tau[1] == pytest.approx(math.pi / (1000 * 0.5))
    assert traj.tau[-1] + traj.tau[1] == pytest.approx(160 * math.pi)
    held = traj.force[1:-4].reshape(-1, 5)   # zero-order hold: samples 5j+1 .. 5j+5 agree
    assert np.all(held == held[:, :1])
    assert traj.force[0] == 0.0 and traj.force[1] != 0.0


@pytest.mark.parametrize('mode', ['fl', 'fuzzy', 'adaptive'])
def test_controlled_metrics_match_the_reference(runs, mode):
    m = runs[mode][3]
    (max_abs, rms, mean), tol = REFERENCE[mode]
    assert m['max_abs_error'] == pytest.approx(max_abs, rel=tol)
    assert m['rms_error'] == pytest.approx(rms, rel=tol)
    assert m['mean_error'] == pytest.approx(mean, rel=tol)
    assert m['snap_through_count'] == 0


def test_fuzzy_beats_fl_and_adaptive_beats_fuzzy(runs):
    """Each mode's rms and max error is below the previous one's (by 10x, then 3x)."""
    for key in ('rms_error', 'max_abs_error'):
        fl, fuzzy, adaptive = (runs[m][3][key] for m in ('fl', 'fuzzy', 'adaptive'))
        assert fl > 10 * fuzzy, key
        assert fuzzy > 3 * adaptive, key


def test_uncontrolled_response_is_large_and_snaps_through(runs):
    _, _, traj, m = runs['off']
    assert m['snap_through_count'] >= 4
    assert 0.70 < np.max(np.abs(traj.x)) < 0.76
    assert m['rms_force'] == 0.0


def test_long_uncontrolled_run_snaps_about_every_five_periods():
    plant, controller, _ = load_scenario(PAPER_YAML, ["fuzzy_fl_controller.mode='off'"])
    traj = simulate(plant, controller, 200)
    rate = snap_through_count(traj.x) / 200
    assert 0.12 < rate < 0.35        # about 0.2 per forcing period


@pytest.mark.parametrize('mode', ['fl', 'fuzzy', 'adaptive'])
def test_error_within_the_theorem_bound(runs, mode):
    """|x_tilde| <= eps / lambda^2 with eps = max |d - d_hat| over the last half (n = 2)."""
    plant, controller, traj, m = runs[mode]
    half = len(traj.x) // 2
    d = lumped_disturbance(traj, plant, controller)
    eps = np.max(np.abs(d[half:] - traj.disturbance_estimate[half:]))
    k0, _ = gains(controller.config.lam)
    assert m['max_abs_error'] <= eps / k0


def test_adaptive_rule_outputs_stay_projected(runs):
    _, controller, _, _ = runs['adaptive']
    assert max(abs(d) for d in controller.law.outputs) <= controller.config.output_bound
    assert any(d != 0.0 for d in controller.law.outputs)


def test_adaptation_without_projection_drifts_until_the_loop_fails():
    """The same law with the bound lifted: the rule outputs drift and the error grows."""
    plant, controller, _ = load_scenario(PAPER_YAML, ["fuzzy_fl_controller.mode='adaptive'",
                                                      'fuzzy_fl_controller.output_bound=1e6'])
    traj = simulate(plant, controller, 40)
    m = compute_metrics(traj.x, traj.force, 0.68)
    assert max(abs(d) for d in controller.law.outputs) > 1.0   # 20x past D_max
    assert m['max_abs_error'] > 0.1 and m['max_abs_force'] == controller.config.force_limit
