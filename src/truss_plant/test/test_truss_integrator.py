"""RK4 integrator, zero-order hold and chaos indicators of the uncontrolled truss."""

import math

import pytest

from truss_plant.core.chaos import largest_lyapunov_exponent, poincare_section
from truss_plant.core.integrator import TrussSimulator, rk4_step
from truss_plant.core.model import PlantConfig, TrussParams, unforced_equilibria


def test_rk4_is_fourth_order():
    p = TrussParams(theta=0.69, gamma=0.02, omega=0.5, xi=0.05, b=0.866, alpha2=124.0,
                    alpha3=14500.0)

    def run(h, n):
        x, v = 0.3, 0.0
        for k in range(n):
            x, v = rk4_step(k * h, x, v, 0.01, h, p)
        return x

    t_end = 2.0
    ref = run(t_end / 3200, 3200)
    e1 = abs(run(t_end / 50, 50) - ref)
    e2 = abs(run(t_end / 100, 100) - ref)
    assert 12.0 < e1 / e2 < 20.0  # 2^4 = 16


def test_rk4_evaluates_forcing_inside_the_stages():
    # x'' = gamma sin(Omega tau) only (no stiffness, no damping): RK4 is Simpson's rule
    p = TrussParams(theta=1.0, gamma=1.0, omega=1.0, xi=0.0, b=1.0, alpha2=0.0, alpha3=1e-300)
    h = 0.1
    _, v = rk4_step(0.3, 0.0, 0.0, 0.0, h, p)
    simpson = h / 6 * (math.sin(0.3) + 4 * math.sin(0.35) + math.sin(0.4))
    assert v == pytest.approx(simpson, rel=1e-6)


def test_simulator_holds_the_force_and_keeps_exact_time():
    cfg = PlantConfig.from_dict({'gamma': 0.0, 'initial_state': [0.682843, 0.0]})
    sim = TrussSimulator(cfg)
    sim.apply_force(0.05)
    for _ in range(1000):
        sim.step()
    assert sim.force == 0.05
    assert sim.tau == 1000 * cfg.step_size
    assert sim.x > 0.682843  # a positive force pushes x up from the stable well


def test_unforced_truss_settles_in_a_stable_equilibrium():
    cfg = PlantConfig.from_dict({'gamma': 0.0, 'initial_state': [0.62, 0.0]})
    sim = TrussSimulator(cfg)
    for _ in range(60000):
        sim.step()
    t = cfg.truss                      # the equilibria of the simulated truss's own parameters
    stable = [x for x, s in unforced_equilibria(t.theta, t.alpha2, t.alpha3, t.b) if s]
    assert min(abs(sim.x - x) for x in stable) < 1e-4


def test_uncontrolled_truss_is_chaotic():
    cfg = PlantConfig.from_dict({})
    lle = largest_lyapunov_exponent(cfg, periods=100)
    assert 0.06 < lle < 0.13   # about 0.095 per unit tau over long runs


def test_poincare_section_is_not_periodic():
    cfg = PlantConfig.from_dict({})
    pts = poincare_section(cfg, periods=30, transient_periods=10)
    assert len(pts) == 30
    xs = sorted(round(x, 3) for x, _ in pts)
    assert len(set(xs)) > 20          # no short periodic orbit: the points scatter
    assert min(xs) < 0 < max(xs)      # and visit both wells
