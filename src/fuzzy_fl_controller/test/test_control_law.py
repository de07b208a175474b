"""Feedback linearization, fuzzy compensation, adaptation with projection, validation."""

from hypothesis import given
from hypothesis import strategies as st
import pytest

from fuzzy_fl_controller.core.control_law import gains
from fuzzy_fl_controller.core.controller import Controller, ControllerConfig
from truss_plant.core.model import restoring_force
from truss_runtime.params import ParameterError


def test_binomial_gains():
    assert gains(0.6) == pytest.approx((0.36, 1.2))


def test_fl_law_is_minus_f_hat_minus_pd():
    ctl = Controller.from_dict({'mode': 'fl'})
    x, v = 0.62, -0.03
    out = ctl.compute(x, v)
    f_hat = -0.05 * v - restoring_force(x, 0.69, 100.0, 11500.0, 0.866)
    e, ed = x - 0.68, v
    assert out.force == pytest.approx(-f_hat - 0.36 * e - 1.2 * ed, rel=1e-14)
    assert out.s == pytest.approx(1.2 * ed + 0.36 * e)
    assert out.disturbance_estimate == 0.0


def test_fuzzy_law_subtracts_d_hat():
    fl = Controller.from_dict({'mode': 'fl'})
    fz = Controller.from_dict({'mode': 'fuzzy'})
    a, b = fl.compute(0.7, 0.01), fz.compute(0.7, 0.01)
    assert b.disturbance_estimate > 0.0           # s > 0 fires the positive rules
    assert b.force == pytest.approx(a.force - b.disturbance_estimate, rel=1e-14)
    assert sum(b.activations) == pytest.approx(1.0)


def test_off_mode_gives_zero_force_but_reports_errors():
    out = Controller.from_dict({'mode': 'off'}).compute(0.3, 0.0)
    assert out.force == 0.0
    assert out.error == pytest.approx(0.3 - 0.68)


def test_saturation_is_flagged():
    ctl = Controller.from_dict({'mode': 'fl', 'force_limit': 0.01})
    out = ctl.compute(0.3, 0.0)
    assert out.saturated and out.force == 0.01 and out.force_unsaturated > 0.01


def test_adaptation_starts_at_zero_and_follows_the_law():
    ctl = Controller.from_dict({'mode': 'adaptive'})
    first = ctl.compute(0.69, 0.0)
    assert first.rule_outputs == [0.0] * 6 and first.disturbance_estimate == 0.0
    s = first.s
    t_c = ctl.config.control_period
    expected = [50.0 * s * p * t_c for p in first.activations]
    assert ctl.law.outputs == pytest.approx(expected)


def test_projection_holds_the_rule_outputs_within_the_bound():
    ctl = Controller.from_dict({'mode': 'adaptive', 'adaptation_rate': 1e6,
                                                'output_bound': 0.02})
    for x in (0.9, 0.4, 0.9, 0.75, 0.5):
        ctl.compute(x, 0.0)
        assert max(abs(d) for d in ctl.law.outputs) <= 0.02
    assert max(abs(d) for d in ctl.law.outputs) == 0.02


def test_reconfigure_keeps_the_law_state_and_a_mode_switch_resets_it():
    ctl = Controller.from_dict({'mode': 'adaptive'})
    ctl.compute(0.75, 0.0)
    learned = list(ctl.law.outputs)
    assert any(learned)
    ctl.reconfigure(**{'lambda': 0.8})             # the same law: its state is kept
    assert ctl.config.lam == 0.8 and ctl.law.outputs == learned
    ctl.reconfigure(mode='fl')
    ctl.reconfigure(mode='adaptive')               # a switch starts the law reset
    assert ctl.config.mode == 'adaptive' and ctl.law.outputs == [0.0] * len(learned)
    with pytest.raises(ParameterError, match="'lambda' = 0.0"):
        ctl.reconfigure(**{'lambda': 0.0})
    assert ctl.config.lam == 0.8   # a rejected change leaves the config as it was
    with pytest.raises(ParameterError, match="'mode' = 'nope'.*'fuzzy'"):
        ctl.reconfigure(mode='nope')
    assert ctl.config.mode == 'adaptive'


@pytest.mark.parametrize('values, pattern', [
    ({'mode': 'lqr'}, r"'mode' = 'lqr'.*one of 'off', 'fl', 'fuzzy', 'adaptive', 'smc', 'pid', "
                      r"'fuzzy_smc'"),
    ({'mode': False}, r"'mode' = False.*write 'off'"),
    ({'lambda': -0.1}, r"'lambda' = -0.1.*> 0"),
    ({'fuzzy_centers': [0.0, 0.1, 0.05]}, r"'fuzzy_centers'.*strictly increasing"),
    ({'fuzzy_outputs': [0.1, 0.2]}, r"'fuzzy_outputs'.*one output per centre \(6 values"),
    ({'control_rate_factor': 0}, r"'control_rate_factor' = 0"),
    ({'x_desired': [0.68]}, r"'x_desired'.*length 2"),
    ({'lamda': 0.6}, r"'lamda'.*not a parameter of fuzzy_fl_controller"),
    ({'adaptation_rate': 'fast'}, r"'adaptation_rate' = 'fast'.*finite double"),
])
def test_invalid_parameters_are_rejected_with_a_clear_error(values, pattern):
    with pytest.raises(ParameterError, match=pattern):
        ControllerConfig.from_dict(values)


def test_config_round_trips_through_its_parameter_dict():
    cfg = ControllerConfig.from_dict({'mode': 'adaptive', 'lambda': 0.7})
    assert ControllerConfig.from_dict(cfg.as_dict()) == cfg


def test_law_functions_take_floats_and_arrays_alike():
    import numpy as np

    from fuzzy_fl_controller.core import fuzzy
    from fuzzy_fl_controller.core.control_law import adapt, gains, saturate
    centers = [-0.1, -0.05, -0.002, 0.002, 0.05, 0.1]
    s = np.array([-0.3, -0.1, -0.07, -0.002, 0.0, 0.001, 0.05, 0.09, 0.1, 0.4])
    r, w = fuzzy.rule_interval(s, centers)
    for i, si in enumerate(s):
        psi = fuzzy.activations(float(si), centers)
        assert (psi[r[i]], psi[r[i] + 1]) == (1.0 - w[i], w[i]), si
        assert sum(psi) == pytest.approx(1.0)
    lam = np.array([0.3, 0.6])
    assert [g.tolist() for g in gains(lam)] == [list(v) for v in zip(*map(gains, [0.3, 0.6]))]
    u = np.array([-2.0, 0.5, 3.0])
    assert saturate(u, 1.0).tolist() == [saturate(float(v), 1.0) for v in u] == [-1.0, 0.5, 1.0]
    assert adapt(np.array([0.04, 0.0]), 2.0, 0.01, np.array([1.0, 0.3]), 0.05).tolist() == \
        [adapt(0.04, 2.0, 0.01, 1.0, 0.05), adapt(0.0, 2.0, 0.01, 0.3, 0.05)]


def _bisect_interval(s, centers):
    """rule_interval as the piecewise definition reads: the reference of rule_pair."""
    import bisect
    n = len(centers)
    if s <= centers[0]:
        return 0, 0.0
    if s >= centers[-1]:
        return n - 2, 1.0
    if s != s:                          # NaN sorts after every centre
        return n - 2, s
    r = min(bisect.bisect_right(centers, s) - 1, n - 2)
    return r, (s - centers[r]) / (centers[r + 1] - centers[r])


@given(st.lists(st.floats(-1.0, 1.0, allow_subnormal=False), min_size=2, max_size=9,
                unique=True).map(sorted),
       st.floats(allow_nan=True, allow_infinity=True))
def test_the_branch_free_rule_pair_is_the_piecewise_rule_interval_bit_for_bit(centers, s):
    import math

    from fuzzy_fl_controller.core import fuzzy
    for value in (s, *centers, math.nextafter(centers[0], -2.0), math.nan, math.inf, -0.0,
                  0.0):
        got, want = fuzzy.rule_pair(value, centers), _bisect_interval(value, centers)
        assert got[0] == want[0], (value, centers)
        # the one difference, signs of zero: s = -0.0 at C_1 = +0.0 gives w = -0.0
        at_first = value == 0.0 and centers[0] == 0.0 and math.copysign(1.0, value) < 0
        assert math.copysign(1.0, got[1]) == math.copysign(1.0, want[1]) \
            or want[1] != want[1] or (at_first and got[1] == 0.0), (value, centers)
        assert got[1] == want[1] or (got[1] != got[1] and want[1] != want[1]), (value, centers)
