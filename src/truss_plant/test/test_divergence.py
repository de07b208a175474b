"""The one divergence test of the plant core: floats and arrays, initial states, chaos."""

import math

import numpy as np
import pytest

from truss_plant.core import chaos
from truss_plant.core.batch import PlantBatch
from truss_plant.core.divergence import X_BOUND, X_DOT_BOUND, TrussDiverged, within_bound
from truss_plant.core.model import PlantConfig
from truss_runtime.errors import HardwareError
from truss_runtime.params import ParameterError

PLANT = PlantConfig.from_dict({})
STATES = [(0.3, 0.0, True), (-X_BOUND, X_DOT_BOUND, True), (X_BOUND, -X_DOT_BOUND, True),
          (math.nextafter(X_BOUND, math.inf), 0.0, False),
          (0.0, math.nextafter(-X_DOT_BOUND, -math.inf), False), (math.nan, 0.0, False),
          (0.0, math.nan, False), (math.inf, 0.0, False), (0.0, -math.inf, False),
          (7.8e9, 4.6e13, False)]


def test_a_state_is_within_the_bound_when_finite_and_inside_for_floats_and_arrays():
    x, v, expected = (np.array(c) for c in zip(*STATES))
    for xi, vi, ok in STATES:
        assert within_bound(xi, vi) is ok, (xi, vi)
    assert within_bound(x, v).tolist() == expected.tolist()


def test_an_initial_state_beyond_the_bound_is_refused_naming_it():
    with pytest.raises(ParameterError, match=r"'initial_state' = \[200.0, 0.0\].*abs\(x\) <= 100"):
        PlantConfig.from_dict({'initial_state': [200.0, 0.0]})
    with pytest.raises(ParameterError, match=r"'initial_state'.*scenario 1"):
        PlantBatch.from_config(PLANT, initial_state=[[0.3, 0.0], [0.0, 2e4], [0.1, 0.0]])
    assert PlantConfig.from_dict({'initial_state': [5.0, 0.0]}).initial_state == (5.0, 0.0)


def test_the_error_of_a_diverged_sample_names_step_tau_and_state():
    exc = TrussDiverged(11, 11 * PLANT.step_size, 3.2e11, math.nan)
    assert isinstance(exc, HardwareError)       # the fault path logs its reason, no traceback
    assert str(exc).startswith('the truss diverged at step 11, tau = 0.0691150384: '
                               'x = 3.2e+11, x_dot = nan'), str(exc)
    assert (exc.step, exc.x) == (11, 3.2e11)


def test_a_diverged_truss_has_no_lyapunov_exponent():
    """Check that a truss beyond the bound, finite or not, has no exponent.

    A soft spring (theta = 5, alpha2 = 0, alpha3 = 1e-15) forced at gamma = 1e4 swings to
    |x| ~ 155: finite, but beyond the bound, so diverged (200 steps per period suffice).
    """
    coarse = PlantConfig.from_dict({'plant_rate_factor': 100.0})
    plants = PlantBatch.from_config(coarse, theta=[0.69, 5.0], alpha2=[124.0, 0.0],
                                    alpha3=[14500.0, 1e-15], gamma=[0.02, 1e4])
    xs, vs = chaos.poincare_batch(plants, periods=1, transient_periods=0)
    assert np.isfinite(xs).all() and within_bound(xs, vs).ravel().tolist() == [True, False]
    lle = chaos.largest_lyapunov_batch(plants, periods=1, transient_periods=0)
    assert math.isfinite(lle[0]) and math.isnan(lle[1])
    assert math.isnan(chaos.largest_lyapunov_exponent(plants.config(1), periods=1,
                                                      transient_periods=0))
