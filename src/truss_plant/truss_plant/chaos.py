"""Chaos indicators of the uncontrolled truss: largest Lyapunov exponent, Poincare section."""

import math
from typing import List, Tuple

from truss_plant.integrator import rk4_step
from truss_plant.model import PlantConfig, TrussParams, restoring_force, \
    restoring_force_stiffness


def _tangent_rk4_step(tau: float, x: float, v: float, dx: float, dv: float, h: float,
                      p: TrussParams) -> Tuple[float, float, float, float]:
    """RK4 step of the truss together with its variational equation.

    dx' = dv,  dv' = -xi dv - g'(x) dx  (linearisation of the nondimensional motion).
    """
    def f(t, x, v, dx, dv):
        acc = (p.gamma * math.sin(p.omega * t) - p.xi * v
               - restoring_force(x, p.theta, p.alpha2, p.alpha3, p.b))
        k = restoring_force_stiffness(x, p.theta, p.alpha2, p.alpha3, p.b)
        return v, acc, dv, -p.xi * dv - k * dx

    hh = 0.5 * h
    a = f(tau, x, v, dx, dv)
    b = f(tau + hh, x + hh * a[0], v + hh * a[1], dx + hh * a[2], dv + hh * a[3])
    c = f(tau + hh, x + hh * b[0], v + hh * b[1], dx + hh * b[2], dv + hh * b[3])
    d = f(tau + h, x + h * c[0], v + h * c[1], dx + h * c[2], dv + h * c[3])
    s = h / 6.0
    return (x + s * (a[0] + 2 * b[0] + 2 * c[0] + d[0]),
            v + s * (a[1] + 2 * b[1] + 2 * c[1] + d[1]),
            dx + s * (a[2] + 2 * b[2] + 2 * c[2] + d[2]),
            dv + s * (a[3] + 2 * b[3] + 2 * c[3] + d[3]))


def largest_lyapunov_exponent(config: PlantConfig, periods: int,
                              transient_periods: int = 10) -> float:
    """Largest Lyapunov exponent per unit tau of the uncontrolled, forced truss.

    Benettin's method on the variational equation: the tangent vector is renormalised once
    per forcing period and the exponent is the mean log growth over ``periods`` periods,
    after ``transient_periods`` periods are discarded.
    """
    p, h = config.truss, config.step_size
    steps_per_period = int(round(2.0 * config.plant_rate_factor))
    x, v = config.initial_state
    k = 0
    for _ in range(transient_periods * steps_per_period):
        x, v = rk4_step(k * h, x, v, 0.0, h, p)
        k += 1
    dx, dv = 1.0, 0.0
    log_sum = 0.0
    for _ in range(periods):
        for _ in range(steps_per_period):
            x, v, dx, dv = _tangent_rk4_step(k * h, x, v, dx, dv, h, p)
            k += 1
        norm = math.hypot(dx, dv)
        log_sum += math.log(norm)
        dx, dv = dx / norm, dv / norm
    return log_sum / (periods * steps_per_period * h)


def poincare_section(config: PlantConfig, periods: int,
                     transient_periods: int = 0) -> List[Tuple[float, float]]:
    """Stroboscopic map of the uncontrolled truss: (x, x') at tau = 2 pi n / Omega."""
    p, h = config.truss, config.step_size
    steps_per_period = int(round(2.0 * config.plant_rate_factor))
    x, v = config.initial_state
    points = []
    k = 0
    for n in range(transient_periods + periods):
        for _ in range(steps_per_period):
            x, v = rk4_step(k * h, x, v, 0.0, h, p)
            k += 1
        if n >= transient_periods:
            points.append((x, v))
    return points
