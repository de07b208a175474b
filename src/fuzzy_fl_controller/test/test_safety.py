"""The controller's safety layer, with property-based tests (hypothesis) over the core."""

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from fuzzy_fl_controller.core import batch
from fuzzy_fl_controller.core.closed_loop import simulate
from fuzzy_fl_controller.core.controller import Controller, ControllerConfig, law_names
from fuzzy_fl_controller.core.metrics import compute_metrics
from fuzzy_fl_controller.core.safety import SafeController, state_fault
from fuzzy_fl_controller.parameters import controller_node_params
from truss_plant.core.model import PlantConfig
from truss_plant.parameters import DRIVER_NODE_PARAMS
from truss_runtime.params import ParameterError, validate

BOUNDS = (-1.5, 1.5, -20.0, 20.0)
finite_in_bounds = st.tuples(st.floats(BOUNDS[0], BOUNDS[1]), st.floats(BOUNDS[2], BOUNDS[3]))
positive = st.floats(1e-6, 1e6)


def test_state_checks_name_the_fault():
    assert state_fault(0.3, 0.0, BOUNDS) is None
    assert state_fault(float('nan'), 0.0, BOUNDS) == 'state_non_finite'
    assert state_fault(0.0, float('-inf'), BOUNDS) == 'state_non_finite'
    assert state_fault(1.6, 0.0, BOUNDS) == 'state_out_of_bounds'
    assert state_fault(0.0, -25.0, BOUNDS) == 'state_out_of_bounds'


def test_a_rejected_state_gets_the_safe_command_and_leaves_adaptation_alone():
    law = Controller.from_dict({'mode': 'adaptive'})
    safe = SafeController(law, BOUNDS)
    law.compute(0.5, 0.0)
    before = list(law.law.outputs)
    for x, v in ((float('nan'), 0.0), (1e300, 0.0), (0.0, float('inf'))):
        out = safe.compute(x, v)
        assert out.force == 0.0 and out.fault.startswith('state_')
        assert all(math.isfinite(f) for f in (out.error, out.error_dot, out.s))
    assert law.law.outputs == before
    assert safe.compute(0.5, 0.0).fault == ''


def test_extreme_estimates_never_give_a_non_finite_force():
    law = Controller.from_dict({'alpha2_hat': 1e308, 'alpha3_hat': 1e308})
    out = SafeController(law, BOUNDS).compute(1.4, 19.0)
    assert math.isfinite(out.force) and abs(out.force) <= law.config.force_limit


def test_a_force_not_finite_is_the_safe_command_in_the_node_offline_and_in_the_kernel():
    """With lambda = 1e200, k0 = inf: the FL force is +-inf (NaN at e = 0) at every sample.

    The node's rule makes it the safe command (zero force, fault force_non_finite), not a
    saturated +-force_limit; the offline loop and the batch kernel apply the same rule, so
    the run is the uncontrolled one, bit for bit, in all three.
    """
    fl = ControllerConfig.from_dict({'mode': 'fl', 'lambda': 1e200})
    safe = SafeController(Controller(fl), BOUNDS)
    for x in (0.3, fl.x_desired[0]):                  # +-inf, and inf * 0 = NaN
        out = safe.compute(x, 0.0)
        assert (out.force, out.fault) == (0.0, 'force_non_finite')
    plant = PlantConfig.from_dict({})
    run = simulate(plant, Controller(fl), 1)
    off = simulate(plant, Controller.from_dict({'mode': 'off'}), 1)
    assert run.safe_commands == len(run.x) // 5 and off.safe_commands == 0
    assert np.array_equal(run.x, off.x) and not run.force.any()
    result = batch.simulate_batch(batch.PlantBatch.from_config(plant, size=2),
                                  batch.ControllerBatch.from_config(
                                      fl, mode=['fl', 'off'], lam=[1e200, 0.6]), 1)
    for key, values in result.metrics.items():              # the kernel: fl is off
        assert values[0] == values[1] or np.isnan(values[0]) and np.isnan(values[1]), key
    assert result.final_state[0].tolist() == [off.x[-1], off.x_dot[-1]]
    expected = compute_metrics(off.x, off.force, fl.x_desired[0])   # not the sums (order)
    for key in ('max_abs_error', 'max_abs_force', 'snap_through_count', 'x_final'):
        assert result.metrics[key][0] == expected[key], key


@settings(max_examples=300, deadline=None)
@given(state=finite_in_bounds, mode=st.sampled_from(law_names()), lam=positive,
       limit=st.floats(1e-3, 1e3), alpha2=st.floats(0.0, 1e6), alpha3=st.floats(0.0, 1e8),
       theta=st.floats(1e-3, 10.0), b=st.floats(1e-3, 1.0), steps=st.integers(1, 5))
def test_any_state_within_bounds_gives_a_finite_force_within_the_limit(
        state, mode, lam, limit, alpha2, alpha3, theta, b, steps):
    law = Controller.from_dict(
        {'mode': mode, 'lambda': lam, 'force_limit': limit, 'alpha2_hat': alpha2,
         'alpha3_hat': alpha3, 'theta': theta, 'b': b})
    safe = SafeController(law, BOUNDS)
    for _ in range(steps):                       # adaptation state included
        out = safe.compute(*state)
        assert math.isfinite(out.force) and abs(out.force) <= limit
        assert out.saturated == (out.force != out.force_unsaturated)


bad_numbers = st.sampled_from([float('nan'), float('inf'), float('-inf')])


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_any_invalid_parameter_raises_an_error_that_names_it(data):
    """An out-of-range, non-finite or wrongly typed value of any parameter is refused.

    Over every parameter of both nodes (the driver's too), with the error naming it.
    """
    owner, specs = data.draw(st.sampled_from([('fuzzy_fl_controller', controller_node_params()),
                                              ('truss_plant', DRIVER_NODE_PARAMS)]))
    spec = data.draw(st.sampled_from(specs))
    candidates = [st.just('not a number') if spec.type != 'string' else st.just(12.5)]
    if spec.type == 'integer':
        candidates.append(st.floats(0.5, 1e3).filter(lambda v: v != int(v)))
        if spec.minimum is not None:
            candidates.append(st.integers(-10**6, int(spec.minimum) - 1))
        if spec.maximum is not None:
            candidates.append(st.integers(int(spec.maximum) + 1, 10**9))
    if spec.type == 'double':
        candidates.append(bad_numbers)
        if spec.minimum is not None:
            candidates.append(st.floats(-1e9, spec.minimum, exclude_max=not
                                        spec.exclusive_minimum).filter(
                lambda v: v < spec.minimum or (spec.exclusive_minimum and v == spec.minimum)))
        if spec.maximum is not None:
            candidates.append(st.floats(spec.maximum, 1e9, exclude_min=True))
    if spec.type == 'double[]':
        candidates.append(st.lists(bad_numbers, min_size=1, max_size=6))
        if spec.length is not None:
            candidates.append(st.lists(st.floats(-1.0, 1.0), min_size=spec.length + 1,
                                       max_size=spec.length + 3))
    if spec.type == 'string' and spec.choices is not None:
        candidates.append(st.text(min_size=1).filter(lambda t: t not in spec.choices))
    value = data.draw(st.one_of(*candidates))
    values = {spec.name: value}
    with pytest.raises(ParameterError) as info:
        validate(specs, values, owner=owner)
    assert spec.name in str(info.value)
