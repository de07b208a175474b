"""The vectorized batch engine against the scalar core; the sweep command line."""


import numpy as np
import pytest

from fuzzy_fl_controller.core import batch
from fuzzy_fl_controller.core.closed_loop import simulate, theorem_numbers
from fuzzy_fl_controller.core.controller import Controller, ControllerConfig
from fuzzy_fl_controller.core.laws import registry
from fuzzy_fl_controller.core.metrics import (
    DIVERGENCE_KEYS,
    METRIC_KEYS,
    THEOREM_KEYS,
    compute_metrics,
)
from truss_plant.core import chaos
from truss_plant.core.integrator import rk4_step
from truss_plant.core.model import PlantConfig
from truss_runtime.params import ParameterError

TOL = 1e-9
SUMMED = ('rms_error', 'mean_error', 'rms_force')
PLANT = PlantConfig.from_dict({})
CONTROLLER = ControllerConfig.from_dict({})


LAWS = list(registry.BUILTIN)           # off, fl, fuzzy, adaptive, smc, pid, fuzzy_smc
PID_CLAMPED = 12                         # a pid scenario whose integral reaches the clamp


def _heterogeneous(m: int = 2 * len(LAWS)):
    """Return ``m`` scenarios differing in every per-scenario parameter; every built-in law.

    The laws' own parameters too (``LAW.PARAM`` columns), in one batch of mixed modes.
    """
    rng = np.random.default_rng(7)
    modes = LAWS * (m // len(LAWS))
    x0 = rng.uniform(-0.8, 0.8, m)
    x0[0] = 0.0                        # snap_through_count must skip x = 0 samples
    plants = batch.PlantBatch.from_config(
        PLANT, alpha2=124 * rng.uniform(0.8, 1.2, m), alpha3=14500 * rng.uniform(0.8, 1.2, m),
        gamma=rng.uniform(0.01, 0.08, m), xi=rng.uniform(0.03, 0.08, m),
        theta=rng.uniform(0.65, 0.72, m), b=rng.uniform(0.85, 0.88, m),
        initial_state=np.column_stack([x0, rng.uniform(-0.1, 0.1, m)]))
    force_limit = np.full(m, 10.0)
    force_limit[1] = 0.005             # an fl scenario that saturates (also in the last half)
    rate = rng.uniform(10, 100, m)
    rate[3] = 1e5                      # an adaptive scenario pinned at the projection bound
    integral_limit = rng.uniform(0.5, 1.0, m)
    integral_limit[PID_CLAMPED] = 1e-3
    laws = {'smc.switching_gain': rng.uniform(0.01, 0.1, m),
            'smc.boundary_layer': rng.uniform(0.005, 0.05, m),
            'fuzzy_smc.switching_gain': rng.uniform(0.01, 0.1, m),
            'fuzzy_smc.boundary_layer': rng.uniform(0.005, 0.05, m),
            'pid.kp': rng.uniform(0.2, 0.6, m), 'pid.kd': rng.uniform(0.8, 1.6, m),
            'pid.ki': rng.uniform(0.02, 0.2, m), 'pid.integral_limit': integral_limit}
    ctls = batch.ControllerBatch.from_config(
        CONTROLLER, mode=modes, lam=rng.uniform(0.4, 0.9, m),
        alpha2_hat=rng.uniform(90, 130, m), alpha3_hat=rng.uniform(1.1e4, 1.6e4, m),
        theta=rng.uniform(0.66, 0.71, m), b=rng.uniform(0.86, 0.87, m),
        xi=rng.uniform(0.04, 0.06, m),
        x_desired=np.column_stack([rng.uniform(0.6, 0.75, m), np.zeros(m)]),
        fuzzy_outputs=np.sort(rng.uniform(-0.06, 0.06, (m, 6)), axis=1),
        adaptation_rate=rate, output_bound=rng.uniform(0.02, 0.06, m),
        force_limit=force_limit, **laws)
    return plants, ctls


def test_batch_reproduces_the_scalar_core_in_all_modes():
    plants, ctls = _heterogeneous()
    periods = 4
    result = batch.simulate_batch(plants, ctls, periods)
    assert (batch.kernel_codes(ctls) >= 0).all()       # every built-in law in the kernel
    worst = 0.0
    integrals = {}
    for i in range(len(plants)):
        cfg = ctls.config(i)
        controller = Controller(cfg)
        traj = simulate(plants.config(i), controller, periods)
        ref = compute_metrics(traj.x, traj.force, cfg.x_desired[0])
        got = result.row(i)
        assert set(got) == set(METRIC_KEYS + DIVERGENCE_KEYS) and not got['diverged']
        assert got['snap_through_count'] == ref['snap_through_count'], (i, cfg.mode)
        for k in METRIC_KEYS:
            if k in SUMMED:         # summation order differs (streamed vs np.mean's pairwise)
                assert abs(got[k] - ref[k]) <= TOL, (i, cfg.mode, k, got[k], ref[k])
            else:                   # the same operations on the same numbers: to the last bit
                assert got[k] == ref[k], (i, cfg.mode, k, got[k], ref[k])
            worst = max(worst, abs(got[k] - ref[k]))
        assert result.final_state[i].tolist() == [traj.x[-1], traj.x_dot[-1]], (i, cfg.mode)
        assert result.rule_outputs[i].tolist() == list(controller.rule_outputs()), i
        if cfg.mode == 'pid':
            integrals[i] = controller.law.integral
    # the scenarios exercise what they are meant to
    snaps = result.metrics['snap_through_count']
    assert snaps[ctls.mode == 0].max() > 0, 'some uncontrolled truss should snap through'
    assert result.metrics['max_abs_force'][1] == 0.005
    assert np.max(np.abs(result.rule_outputs[3])) == ctls.output_bound[3]
    adapted = result.rule_outputs[ctls.mode == LAWS.index('fuzzy_smc')]
    assert (np.abs(adapted).max(axis=1) > 0).all()               # fuzzy_smc adapts D_hat
    assert not result.rule_outputs[np.isin(ctls.mode, [LAWS.index('smc'),
                                                       LAWS.index('pid')])].any()
    assert abs(integrals[PID_CLAMPED]) == 1e-3                  # the anti-windup clamp
    assert all(0 < abs(v) < ctls.law_column('pid.integral_limit')[i]
               for i, v in integrals.items() if i != PID_CLAMPED)
    assert worst < TOL


def test_theorem_numbers_of_the_batch_are_those_of_the_scalar_trajectory():
    plants, ctls = _heterogeneous()
    result = batch.simulate_batch(plants, ctls, 3, theorem=True)
    assert set(THEOREM_KEYS) <= set(result.metrics)
    for i in range(len(plants)):
        cfg = ctls.config(i)
        traj = simulate(plants.config(i), Controller(cfg), 3)
        ref = theorem_numbers(traj, plants.config(i), cfg)
        got = result.row(i)
        for k in THEOREM_KEYS:          # maxima of the same numbers: to the last bit
            assert got[k] == ref[k], (i, cfg.mode, k, got[k], ref[k])
    assert result.metrics['theorem_holds'].any()
    assert (result.metrics['sampled_loop_residual'] > 0).all()


def test_projection_keeps_the_adaptive_outputs_within_the_bound():
    m = 4
    plants = batch.PlantBatch.from_config(PLANT, size=m, gamma=[0.0, 0.02, 0.05, 0.1])
    ctls = batch.ControllerBatch.from_config(CONTROLLER, size=m, mode='adaptive',
                                             adaptation_rate=1e6, output_bound=[0.01, 0.02,
                                                                                0.03, 0.04])
    result = batch.simulate_batch(plants, ctls, 1)
    bound = ctls.output_bound[:, None]
    assert np.all(np.abs(result.rule_outputs) <= bound)
    assert np.all(np.max(np.abs(result.rule_outputs), axis=1) == ctls.output_bound)
    ctl = Controller(ctls.config(2))
    simulate(plants.config(2), ctl, 1)
    np.testing.assert_allclose(result.rule_outputs[2], ctl.law.outputs, rtol=0, atol=TOL)


def test_one_mode_per_batch_and_mixed_modes_agree():
    plants = batch.PlantBatch.from_config(PLANT, size=3, gamma=[0.02, 0.04, 0.06])
    mixed = batch.simulate_batch(plants.take(np.array([0, 1, 2, 0, 1, 2])),
                                 batch.ControllerBatch.from_config(
                                     CONTROLLER, mode=['fl'] * 3 + ['fuzzy'] * 3), 1)
    fl = batch.simulate_batch(plants, batch.ControllerBatch.from_config(
        CONTROLLER, size=3, mode='fl'), 1)
    for k in METRIC_KEYS:
        np.testing.assert_array_equal(mixed.metrics[k][:3], fl.metrics[k])
    assert not np.array_equal(mixed.metrics['rms_error'][3:], fl.metrics['rms_error'])


def test_invalid_scenario_is_rejected_with_its_index():
    with pytest.raises(ParameterError, match=r"'b'.*scenario 2"):
        batch.PlantBatch.from_config(PLANT, b=[0.8, 0.9, 1.5])
    with pytest.raises(ParameterError, match=r"'mode'"):
        batch.ControllerBatch.from_config(CONTROLLER, mode=['fl', 'fast'])
    with pytest.raises(ParameterError, match=r"'force_limit'.*scenario 1"):
        batch.ControllerBatch.from_config(CONTROLLER, force_limit=[1.0, 0.0])


def test_poincare_map_and_lyapunov_exponent_match_truss_plant_chaos():
    gammas = [0.02, 0.05]
    plants = batch.PlantBatch.from_config(PLANT, gamma=gammas)
    xs, vs = chaos.poincare_batch(plants, periods=4, transient_periods=2)
    lle = chaos.largest_lyapunov_batch(plants, periods=3, transient_periods=1)
    for i in range(len(gammas)):
        points = chaos.poincare_section(plants.config(i), periods=4, transient_periods=2)
        assert xs[i].tolist() == [p[0] for p in points]
        assert vs[i].tolist() == [p[1] for p in points]
        # and the batch of floats is the scalar plant stepped alone
        x, v = plants.config(i).initial_state
        h = plants.step_size
        for k in range(3 * plants.steps_per_period):      # transient 2, then the first
            x, v = rk4_step(k * h, x, v, 0.0, h, plants.config(i).truss)
        assert (x, v) == points[0]
    ref = chaos.largest_lyapunov_exponent(plants.config(1), periods=3, transient_periods=1)
    assert abs(lle[1] - ref) <= TOL, (lle[1], ref)
    assert lle[0] != lle[1]


def test_the_compiled_excitation_table_is_that_of_math_sin_bit_for_bit():
    """The sin of numba is libm's, as math.sin (no vector library such as SVML in between)."""
    import math

    from fuzzy_fl_controller.core.batch_kernel import excitation_table, excitation_values
    for omega, h, n in ((1.0, math.pi / 100, 20000), (0.73, 0.0123, 5000), (2.9, 1e-3, 3000)):
        compiled, python = excitation_table(omega, h, n), excitation_values(omega, h, n)
        assert all(np.array_equal(c, p) for c, p in zip(compiled, python)), (omega, h)
