"""A run that diverges is a result: the scalar core and the batch engine end it alike."""

import math

import numpy as np
import pytest

from fuzzy_fl_controller.core import batch, fuzzy
from fuzzy_fl_controller.core.closed_loop import simulate, theorem_numbers
from fuzzy_fl_controller.core.controller import Controller, ControllerConfig
from fuzzy_fl_controller.core.metrics import (
    DIVERGENCE_KEYS,
    METRIC_KEYS,
    THEOREM_KEYS,
    compute_metrics,
)
from truss_plant.core.divergence import within_bound
from truss_plant.core.integrator import TrussSimulator
from truss_plant.core.model import PlantConfig
from truss_runtime.resources import TooLarge

PLANT = PlantConfig.from_dict({})
CONTROLLER = ControllerConfig.from_dict({})
SUMMED = ('rms_error', 'mean_error', 'rms_force')
# x(0) beyond RK4's reach: diverges at step 1 (x = 7.8e9), or at step 11 (within the third
# control interval) in every mode; x(0) = 2.0 stays; lambda = 1e308 makes k0 = inf and s NaN
# at the first sample and the force NaN: the safe command, zero force, at every sample (the
# node's rule, core/safety.py), so the truss runs uncontrolled and stays, while the adaptive
# rule outputs go NaN, in both engines alike; in fuzzy_smc lambda = 1e308 saturates the force,
# x goes to -0.47, until T_c vartheta s overflows: D_hat_1 is projected to -D_max, its
# neighbour adapts by -inf * 0 = NaN (as mode adaptive would), d_hat and the force are NaN,
# and the safe command holds from there on
X0 = [5.0, 2.2, 2.2, 2.2, 2.0, 0.3, 0.3, 2.2, 2.2, 2.2, 0.3]
MODES = ['fuzzy', 'off', 'fl', 'adaptive', 'fuzzy', 'fuzzy', 'adaptive', 'smc', 'pid',
         'fuzzy_smc', 'fuzzy_smc']
LAMBDA = [0.6] * 5 + [1e308] * 2 + [0.6] * 3 + [1e308]
DIVERGED_AT = [1, 11, 11, 11, None, None, None, 11, 11, 11, None]
UNCONTROLLED = 1


def _scenarios():
    plants = batch.PlantBatch.from_config(PLANT, initial_state=[[x, 0.0] for x in X0])
    return plants, batch.ControllerBatch.from_config(CONTROLLER, mode=MODES, lam=LAMBDA)


def _same(a, b) -> bool:
    """Equal, or both NaN (NaN != NaN)."""
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a)
                      and math.isnan(b))


def test_the_scalar_core_ends_a_diverged_run_at_the_step_it_left_the_bound():
    plants, ctls = _scenarios()
    for i, end in enumerate(DIVERGED_AT):
        cfg = ctls.config(i)
        traj = simulate(plants.config(i), Controller(cfg), 1)
        m = compute_metrics(traj.x, traj.force, cfg.x_desired[0], traj.diverged_tau)
        if end is None:
            assert traj.diverged_tau is None and len(traj.x) == 2000 and not m['diverged']
            assert math.isfinite(m['max_abs_error'])
            continue
        assert len(traj.x) == end and traj.diverged_tau == end * plants.step_size, i
        assert np.all(within_bound(traj.x, traj.x_dot)), i
        assert m['diverged'] and m['diverged_tau'] == traj.diverged_tau
        assert m['max_abs_error'] == math.inf
        assert not any(isinstance(v, float) and math.isnan(v) for v in m.values()), m
        assert theorem_numbers(traj, plants.config(i), cfg)['theorem_holds'] is False


def test_the_uncontrolled_truss_leaves_the_bound_at_the_step_the_run_ends():
    plants, ctls = _scenarios()
    end = DIVERGED_AT[UNCONTROLLED]
    traj = simulate(plants.config(UNCONTROLLED),
                    Controller(ctls.config(UNCONTROLLED)), 1)
    sim = TrussSimulator(plants.config(UNCONTROLLED))          # u = 0 throughout
    for k in range(end):
        assert (sim.x, sim.x_dot) == (traj.x[k], traj.x_dot[k]), k
        sim.step()
    assert not within_bound(sim.x, sim.x_dot) and traj.diverged_tau == sim.tau


def test_a_nan_combined_error_fires_the_last_pair_of_rules_never_beyond():
    centers = CONTROLLER.fuzzy_centers
    r, w = fuzzy.rule_interval(math.nan, centers)
    assert r == len(centers) - 2 and math.isnan(w)
    ra, wa = fuzzy.rule_interval(np.array([math.nan, 0.0, 1.0]), centers)
    assert ra.tolist() == [len(centers) - 2, 2, len(centers) - 2] and math.isnan(wa[0])


def test_the_batch_engine_ends_diverged_runs_bit_for_bit_as_the_scalar_core():
    plants, ctls = _scenarios()
    result = batch.simulate_batch(plants, ctls, 1, theorem=True)
    assert result.metrics['diverged'].tolist() == [e is not None for e in DIVERGED_AT]
    for i, end in enumerate(DIVERGED_AT):
        cfg = ctls.config(i)
        controller = Controller(cfg)
        traj = simulate(plants.config(i), controller, 1)
        ref = compute_metrics(traj.x, traj.force, cfg.x_desired[0], traj.diverged_tau)
        got = result.row(i)
        for k in METRIC_KEYS + DIVERGENCE_KEYS:
            if k in SUMMED:      # summation order differs (streamed vs np.mean's pairwise)
                assert abs(got[k] - ref[k]) <= 1e-12, (i, k, got[k], ref[k])
            else:
                assert got[k] == ref[k], (i, k, got[k], ref[k])
        theorem = theorem_numbers(traj, plants.config(i), cfg)
        for k in THEOREM_KEYS:
            assert got[k] == theorem[k], (i, k, got[k], theorem[k])
        assert result.final_state[i].tolist() == [traj.x[-1], traj.x_dot[-1]], i
        assert all(_same(a, b) for a, b in zip(result.rule_outputs[i].tolist(),
                                               controller.rule_outputs())), i
    assert math.isnan(result.metrics['diverged_tau'][DIVERGED_AT.index(None)])
    adapted = result.rule_outputs[len(DIVERGED_AT) - 1]     # fuzzy_smc at lambda = 1e308
    assert adapted[0] == -CONTROLLER.output_bound and math.isnan(adapted[1])


def test_runs_too_large_for_memory_are_refused_with_the_size_they_need():
    controller = Controller(CONTROLLER)
    with pytest.raises(TooLarge, match=r'2000000000000 plant steps\) needs 72.8 TiB'):
        simulate(PLANT, controller, 1e9)
    plants, ctls = _scenarios()
    with pytest.raises(TooLarge, match=r'excitation table.*needs .*TiB'):
        batch.simulate_batch(plants, ctls, 1e9)
