"""The peer laws smc, pid and fuzzy_smc: their arithmetic, state, validation, the paper case."""

import math
import os

import numpy as np
import pytest

from fuzzy_fl_controller.core import batch
from fuzzy_fl_controller.core.closed_loop import simulate
from fuzzy_fl_controller.core.control_law import (
    boundary_sat,
    integrate_error,
    pid_force,
    pid_surface,
    sliding_force,
    sliding_surface,
    switching_term,
)
from fuzzy_fl_controller.core.controller import Controller, ControllerConfig, controller_params
from fuzzy_fl_controller.core.metrics import compute_metrics
from truss_plant.core.model import PLANT_PARAMS, PlantConfig, restoring_force
from truss_runtime.param_files import load_parameter_file, node_parameters
from truss_runtime.params import ParameterError, pick

PAPER_YAML = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                          'config', 'paper.yaml')
T_C = math.pi / (200.0 * 0.5)          # the default control period pi/(control_rate_factor Omega)
X_D = 0.68


def _f_hat(x, v):
    """f_hat of the default estimates, by hand: -xi_hat x' - g(x; theta, alpha2_hat, ...)."""
    return -0.05 * v - restoring_force(x, 0.69, 100.0, 11500.0, 0.866)


# ---------------------------------------------------------------- the arithmetic, by hand
def test_boundary_sat_is_linear_inside_and_saturates_outside():
    assert [boundary_sat(v) for v in (0.0, 0.25, -0.75, 1.0, 1.5, -3.0, 1e300)] == \
        [0.0, 0.25, -0.75, 1.0, 1.0, -1.0, 1.0]
    assert boundary_sat(np.array([-2.0, -0.5, 0.5, 2.0])).tolist() == [-1.0, -0.5, 0.5, 1.0]
    assert math.isnan(boundary_sat(math.nan))        # a NaN is not hidden behind +-1


def test_switching_term_and_sliding_force_by_hand():
    # s = e' + lambda e = -0.02 + 0.6 * 0.1 = 0.04
    assert sliding_surface(0.1, -0.02, 0.6) == pytest.approx(0.04, rel=1e-15)
    # inside the layer: kappa s / phi = 0.05 * 0.004 / 0.01 = 0.02; outside: +-kappa exactly
    assert switching_term(0.004, 0.05, 0.01) == pytest.approx(0.02, rel=1e-15)
    assert switching_term(0.5, 0.05, 0.01) == 0.05
    assert switching_term(-0.02, 0.05, 0.01) == -0.05
    # u = -f_hat - lambda e' - d_hat - kappa sat = -0.3 - 0.06 - 0.01 - 0.02
    assert sliding_force(0.3, 0.1, 0.6, 0.01, 0.02) == pytest.approx(-0.39, rel=1e-15)


def test_pid_force_and_integral_by_hand():
    # u = -kp e - kd e' - ki I = -0.036 + 0.24 - 0.05
    assert pid_force(0.1, -0.2, 0.5, 0.36, 1.2, 0.1) == pytest.approx(0.154, rel=1e-14)
    assert pid_surface(0.1, -0.2, 0.36, 1.2) == pytest.approx(-0.204, rel=1e-14)
    assert integrate_error(0.1, 0.5, 0.4, 1.0) == pytest.approx(0.3, rel=1e-15)
    assert integrate_error(0.9, 0.5, 0.4, 1.0) == 1.0              # 1.1 clamped
    assert integrate_error(-0.9, -0.5, 0.4, 1.0) == -1.0
    assert integrate_error(np.array([0.9, 0.1]), 0.5, 0.4, 1.0).tolist() == \
        [1.0, integrate_error(0.1, 0.5, 0.4, 1.0)]


# ---------------------------------------------------------------- the laws in the controller
def test_smc_force_status_and_terms():
    ctl = Controller.from_dict({'mode': 'smc'})
    x, v = 0.70, 0.01                      # s = 0.01 + 0.6 * 0.02 = 0.022 > phi: saturated
    out = ctl.compute(x, v)
    assert out.s == pytest.approx(0.022, rel=1e-12)
    assert out.term_names == ('switching',) and out.terms == (0.05,)
    assert out.force == pytest.approx(-_f_hat(x, v) - 0.6 * 0.01 - 0.05, rel=1e-14)
    assert out.disturbance_estimate == 0.0 and out.rule_outputs == [0.0] * 6
    assert sum(out.activations) == pytest.approx(1.0)
    x = X_D + 0.001                        # s = 0.0006 inside the layer: 0.05 * 0.06
    out = ctl.compute(x, 0.0)
    assert out.terms[0] == pytest.approx(0.003, rel=1e-12)
    assert out.force == pytest.approx(-_f_hat(x, 0.0) - 0.003, rel=1e-12)


def test_pid_integral_is_updated_after_the_force_and_clamped():
    ctl = Controller.from_dict({'mode': 'pid', 'pid.ki': 0.5, 'pid.integral_limit': 0.005})
    assert ctl.term_names == ('integral',)
    x = X_D + 0.02                         # e = 0.02, e' = 0
    first = ctl.compute(x, 0.0)
    assert first.terms == (0.0,)           # the I of this force: before the update
    assert first.force == pytest.approx(-0.36 * 0.02, rel=1e-12)
    assert first.s == pytest.approx(0.36 * 0.02, rel=1e-12)             # kd e' + kp e
    assert first.disturbance_estimate == 0.0 and first.rule_outputs == [0.0] * 6
    second = ctl.compute(x, 0.0)
    i1 = 0.02 * T_C                        # 6.28e-4
    assert second.terms[0] == pytest.approx(i1, rel=1e-12)
    assert second.force == pytest.approx(-0.36 * 0.02 - 0.5 * i1, rel=1e-12)
    for _ in range(20):                    # 22 e T_c = 0.0138 > 0.005: clamped
        ctl.compute(x, 0.0)
    assert ctl.law.integral == 0.005
    assert ctl.compute(X_D - 1.0, 0.0).terms == (0.005,)
    assert ctl.law.integral == -0.005      # 0.005 - 1.0 pi/100 clamped at -0.005


def test_a_param_change_keeps_the_integral_and_a_mode_switch_resets_it():
    ctl = Controller.from_dict({'mode': 'pid', 'pid.ki': 0.1})
    for _ in range(3):
        ctl.compute(X_D + 0.05, 0.0)
    learned = ctl.law.integral
    assert learned == pytest.approx(3 * 0.05 * T_C, rel=1e-12)
    ctl.reconfigure(**{'pid.kp': 0.5, 'pid.ki': 0.2})
    assert ctl.law.params['kp'] == 0.5 and ctl.law.integral == learned
    assert ctl.compute(X_D, 0.0).force == pytest.approx(-0.2 * learned, rel=1e-12)
    ctl.reconfigure(mode='smc')
    ctl.reconfigure(mode='pid')
    assert ctl.law.integral == 0.0 and ctl.compute(X_D, 0.0).terms == (0.0,)


def test_fuzzy_smc_adapts_on_its_own_s_from_zero():
    ctl = Controller.from_dict({'mode': 'fuzzy_smc'})
    x = X_D + 0.01                          # s = 0.006: the rules at 0.002 and 0.05 fire
    first = ctl.compute(x, 0.0)
    assert first.rule_outputs == [0.0] * 6 and first.disturbance_estimate == 0.0
    assert first.s == pytest.approx(0.006, rel=1e-12)
    # psi_3 = (0.05 - 0.006) / 0.048, psi_4 = (0.006 - 0.002) / 0.048
    psi = [0.0, 0.0, 0.0, 0.044 / 0.048, 0.004 / 0.048, 0.0]
    assert first.activations == pytest.approx(psi, rel=1e-12)
    assert first.term_names == ('switching',)
    assert first.terms[0] == pytest.approx(0.05 * 0.6, rel=1e-12)      # kappa s/phi
    assert first.force == pytest.approx(-_f_hat(x, 0.0) - 0.03, rel=1e-12)
    expected = [T_C * 50.0 * 0.006 * p for p in psi]                    # T_c vartheta s psi
    assert ctl.law.outputs == pytest.approx(expected, rel=1e-12)
    second = ctl.compute(x, 0.0)
    d_hat = sum(p * d for p, d in zip(psi, expected))
    assert second.rule_outputs == pytest.approx(expected, rel=1e-12)
    assert second.disturbance_estimate == pytest.approx(d_hat, rel=1e-12)
    assert second.force == pytest.approx(-_f_hat(x, 0.0) - d_hat - 0.03, rel=1e-12)
    ctl.reconfigure(mode='smc')
    ctl.reconfigure(mode='fuzzy_smc')
    assert ctl.law.outputs == [0.0] * 6


def test_fuzzy_smc_outputs_stay_within_the_projection_bound():
    ctl = Controller.from_dict({'mode': 'fuzzy_smc', 'adaptation_rate': 1e6,
                                'output_bound': 0.02})
    for x in (0.9, 0.4, 0.9, 0.75, 0.5):
        ctl.compute(x, 0.0)
        assert max(abs(d) for d in ctl.law.outputs) <= 0.02
    assert max(abs(d) for d in ctl.law.outputs) == 0.02


# ---------------------------------------------------------------- validation
BAD = [({'smc.switching_gain': -0.1}, 'smc.switching_gain'),
       ({'smc.switching_gain': 0.0}, 'smc.switching_gain'),
       ({'smc.boundary_layer': 0.0}, 'smc.boundary_layer'),
       ({'fuzzy_smc.switching_gain': -1.0}, 'fuzzy_smc.switching_gain'),
       ({'fuzzy_smc.boundary_layer': 0.0}, 'fuzzy_smc.boundary_layer'),
       ({'pid.kp': -1.0}, 'pid.kp'),
       ({'pid.kd': -0.5}, 'pid.kd'),
       ({'pid.ki': -0.5}, 'pid.ki'),
       ({'pid.integral_limit': 0.0}, 'pid.integral_limit')]


@pytest.mark.parametrize('values, name', BAD)
def test_bad_law_parameters_are_refused_naming_them(values, name):
    with pytest.raises(ParameterError, match=f"'{name}' = "):
        Controller.from_dict({'mode': name.split('.')[0], **values})
    (key, value), = values.items()
    with pytest.raises(ParameterError, match=rf"'{name}' = .*scenario 1"):
        batch.ControllerBatch.from_config(ControllerConfig.from_dict({}),
                                          **{key: [1.0, value]})


def test_the_peer_laws_defaults():
    cfg = ControllerConfig.from_dict({})
    assert cfg.law_params('smc') == {'switching_gain': 0.05, 'boundary_layer': 0.01}
    assert cfg.law_params('fuzzy_smc') == {'switching_gain': 0.05, 'boundary_layer': 0.01}
    assert cfg.law_params('pid') == {'kp': 0.36, 'kd': 1.2, 'ki': 0.0, 'integral_limit': 1.0}


# ---------------------------------------------------------------- the paper case
def test_smc_on_the_paper_case_meets_its_reference():
    """Config/paper.yaml (40 periods, x(0) = 0.3, the alpha estimates 20 % off), mode smc."""
    tree = load_parameter_file(PAPER_YAML)
    plant = PlantConfig.from_dict(pick(PLANT_PARAMS, node_parameters(tree, 'truss_plant')))
    values = pick(controller_params(), node_parameters(tree, 'fuzzy_fl_controller'))
    ctl = Controller.from_dict({**values, 'mode': 'smc'})
    assert plant.initial_state == (0.3, 0.0) and ctl.config.alpha2_hat == 100.0
    traj = simulate(plant, ctl, 40)
    m = compute_metrics(traj.x, traj.force, ctl.config.x_desired[0])
    assert m['max_abs_error'] == pytest.approx(0.006124, rel=0.01)
    assert m['rms_error'] == pytest.approx(0.003647, rel=0.01)
    assert m['snap_through_count'] == 0 and not m['diverged']
