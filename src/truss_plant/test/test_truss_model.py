"""Truss model: constitutive law, kinematics, both forms of the equation of motion."""

import math

import pytest

from truss_plant.core.dimensional import MaterialParams, dimensional_restoring_force
from truss_plant.core.model import (
    PlantConfig,
    TrussParams,
    acceleration,
    potential,
    restoring_force,
    restoring_force_stiffness,
    strain,
    stress,
    unforced_equilibria,
)
from truss_runtime.params import ParameterError

PAPER = dict(theta=0.69, alpha2=1.240e2, alpha3=1.450e4, b=0.866)


def test_restoring_force_vanishes_at_zero_strain():
    x0 = math.sqrt(1.0 - PAPER['b'] ** 2)  # bars at their nominal length L0
    assert strain(x0, PAPER['b']) == pytest.approx(0.0, abs=1e-15)
    assert restoring_force(x0, **PAPER) == pytest.approx(0.0, abs=1e-12)
    assert restoring_force(-x0, **PAPER) == pytest.approx(0.0, abs=1e-12)
    assert restoring_force(0.0, **PAPER) == 0.0


@pytest.mark.parametrize('x', [-0.74, -0.6, -0.3, -0.05, 0.1, 0.4, 0.55, 0.7])
def test_restoring_force_is_gradient_of_free_energy(x):
    h = 1e-6
    dv = (potential(x + h, **PAPER) - potential(x - h, **PAPER)) / (2 * h)
    assert restoring_force(x, **PAPER) == pytest.approx(dv, rel=1e-6, abs=1e-10)


@pytest.mark.parametrize('x', [-0.7, -0.2, 0.0, 0.3, 0.68])
def test_stiffness_is_derivative_of_restoring_force(x):
    h = 1e-6
    dg = (restoring_force(x + h, **PAPER) - restoring_force(x - h, **PAPER)) / (2 * h)
    assert restoring_force_stiffness(x, **PAPER) == pytest.approx(dg, rel=1e-6, abs=1e-8)


def test_stress_polynomial():
    eps = 0.07
    expected = (0.69 - 1) * eps - 124.0 * eps ** 3 + 14500.0 * eps ** 5
    assert stress(eps, 0.69, 124.0, 14500.0) == pytest.approx(expected, rel=1e-14)


def _table1_case():
    mat = MaterialParams()
    theta = 0.69
    area, l0, mass = 1.0e-6, 1.0, 1.0        # any consistent geometry
    big_b = 0.866 * l0
    t = theta * mat.t_m
    omega0_sq = 2 * area * mat.a1 * mat.t_m / (mass * l0)
    return mat, theta, area, l0, mass, big_b, t, omega0_sq


def test_table1_gives_paper_alphas():
    mat = MaterialParams()
    assert mat.a2 / (mat.a1 * mat.t_m) == pytest.approx(1.240e2, rel=1e-3)
    assert mat.a3 / (mat.a1 * mat.t_m) == pytest.approx(1.450e4, rel=1e-3)
    # eq. condition: T_A = T_M + a2^2 / (4 a1 a3)
    assert mat.t_m + mat.a2 ** 2 / (4 * mat.a1 * mat.a3) == pytest.approx(mat.t_a, rel=1e-3)


@pytest.mark.parametrize('x', [-0.7, -0.45, -0.1, 0.2, 0.5, 0.68, 0.74])
def test_nondimensional_form_matches_motion2(x):
    """Eq. motion2 for Table 1's material, divided by m L0 omega0^2, equals x'' of the model."""
    mat, theta, area, l0, mass, big_b, t, omega0_sq = _table1_case()
    p = TrussParams(theta=theta, gamma=0.02, omega=0.5, xi=0.05, b=big_b / l0,
                    alpha2=mat.a2 / (mat.a1 * mat.t_m), alpha3=mat.a3 / (mat.a1 * mat.t_m))
    omega0 = math.sqrt(omega0_sq)
    c = p.xi * mass * omega0
    p0 = p.gamma * mass * l0 * omega0_sq
    w = p.omega * omega0
    big_x, big_x_dot, time = x * l0, 0.3 * l0 * omega0, 1.7 / omega0
    # m X'' + c X' + R(X) = P0 sin(w t)
    big_x_ddot = (p0 * math.sin(w * time) - c * big_x_dot
                  - dimensional_restoring_force(big_x, t, area, l0, big_b, mat)) / mass
    nondim = acceleration(omega0 * time, x, 0.3, 0.0, p)
    # terms of size alpha3 ~ 1e4 cancel: compare to 1e-10 absolute, far below the erratum
    assert nondim == pytest.approx(big_x_ddot / (l0 * omega0_sq), rel=1e-9, abs=1e-10)


def _printed_motion3_restoring(x, theta, alpha2, alpha3, b):
    """Eq. motion3 exactly as printed (its r^2 term carries the erratum)."""
    r = math.sqrt(x * x + b * b)
    return -x * (-((theta - 1) - 3 * alpha2 + 5 * alpha3)
                 + ((theta - 1) - alpha2 + alpha3) / r
                 - (3 * alpha2 - 10 * alpha3) * r
                 + (-alpha2 + 10 * alpha3) * r ** 2
                 + 5 * alpha3 * r ** 3 - alpha3 * r ** 4)


def test_printed_motion3_has_the_sign_error_we_corrected():
    x = 0.3
    ours = restoring_force(x, **PAPER)
    printed = _printed_motion3_restoring(x, **PAPER)
    assert abs(ours - printed) > 1.0   # the printed form is not motion2 ...
    r2 = x * x + PAPER['b'] ** 2       # ... and differs by exactly twice its r^2 term
    assert printed - ours == pytest.approx(-2 * x * (-PAPER['alpha2'] + 10 * PAPER['alpha3'])
                                           * r2, rel=1e-9)


def test_unforced_equilibria_at_paper_temperature():
    eq = unforced_equilibria(**PAPER)
    xs = [x for x, _ in eq]
    expected = [-0.682843, -0.500044, -0.234438, 0.0, 0.234438, 0.500044, 0.682843]
    assert xs == pytest.approx(expected, abs=1e-6)
    stable = {round(x, 6): s for x, s in eq}
    assert stable[0.682843] and stable[-0.682843] and stable[0.234438] and stable[-0.234438]
    assert not stable[0.500044] and not stable[-0.500044] and not stable[0.0]
    for x in xs:
        assert restoring_force(x, **PAPER) == pytest.approx(0.0, abs=1e-12)


def test_austenite_has_only_the_zero_strain_equilibria():
    # theta above theta_A = T_A/T_M: only the eps = 0 solutions (and x = 0) remain
    eq = unforced_equilibria(theta=1.4, alpha2=124.0, alpha3=14500.0, b=0.866)
    assert [x for x, _ in eq] == pytest.approx([-0.500044, 0.0, 0.500044], abs=1e-6)


def test_plant_config_step_and_validation():
    cfg = PlantConfig.from_dict({'omega': 0.5})
    assert cfg.step_size == pytest.approx(math.pi / 500.0)
    assert PlantConfig.from_dict(cfg.as_dict()) == cfg
    with pytest.raises(ParameterError, match=r"'b' = 1.5 .*<= 1"):
        PlantConfig.from_dict({'b': 1.5})
    with pytest.raises(ParameterError, match=r"'initial_state'.*length 2"):
        PlantConfig.from_dict({'initial_state': [0.1]})
    with pytest.raises(ParameterError, match=r"'gama'.*not a parameter of truss_plant"):
        PlantConfig.from_dict({'gama': 0.1})
    with pytest.raises(ParameterError, match=r"'omega' = 0.0 .*> 0"):
        PlantConfig.from_dict({'omega': 0.0})
    with pytest.raises(ParameterError, match=r"'xi' = nan"):
        PlantConfig.from_dict({'xi': float('nan')})


def test_one_definition_for_floats_and_arrays_agrees_to_the_last_bit():
    import numpy as np

    from truss_plant.core.batch import PlantBatch
    from truss_plant.core.model import restoring_force, restoring_force_and_stiffness
    xs = np.linspace(-1.2, 1.2, 101)
    g = restoring_force(xs, **PAPER)
    gk = restoring_force_and_stiffness(xs, **PAPER)
    assert isinstance(g, np.ndarray) and g.shape == xs.shape
    assert g.tolist() == [restoring_force(float(x), **PAPER) for x in xs]
    assert gk[1].tolist() == [restoring_force_and_stiffness(float(x), **PAPER)[1] for x in xs]
    plants = PlantBatch.from_config(PlantConfig.from_dict({}), alpha2=[100.0, 124.0, 150.0])
    xv = np.array([0.3, -0.7, 0.01])
    acc = acceleration(1.25, xv, xv[::-1].copy(), 0.002, plants)
    assert acc.tolist() == [acceleration(1.25, float(xv[i]), float(xv[2 - i]), 0.002,
                                         plants.config(i).truss) for i in range(3)]


def test_range_check_is_one_for_floats_and_arrays():
    import numpy as np

    from truss_plant.core.model import PLANT_PARAMS
    spec = {s.name: s for s in PLANT_PARAMS}['b']      # 0 < b <= 1
    values = np.array([0.5, 0.0, 1.0, 1.5, np.nan, np.inf])
    assert spec.out_of_range(values).tolist() == [False, True, False, True, True, True]
    assert [bool(spec.out_of_range(float(v))) for v in values] == \
        spec.out_of_range(values).tolist()
