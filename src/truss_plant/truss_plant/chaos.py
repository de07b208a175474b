"""Chaos indicators of the uncontrolled truss: largest Lyapunov exponent, Poincare section.

Each indicator is written once, over a :class:`PlantBatch` of M parameter sets (arrays of
shape (M,)); the single-configuration functions run a batch of one. The plant is
:func:`truss_plant.integrator.rk4_step`, the variational equation uses
:func:`truss_plant.model.restoring_force_and_stiffness`.
"""

from typing import Callable, List, Optional, Tuple

import numpy as np

from truss_plant.integrator import rk4_step
from truss_plant.model import PlantConfig, excitation, restoring_force_and_stiffness
from truss_plant.plant_batch import PlantBatch

Progress = Callable[[int, int], None]


def tangent_rk4_step(tau: float, x, v, dx, dv, h: float, p):
    """RK4 step of the truss together with its variational equation (floats or arrays).

    x' = v, v' = gamma sin(Omega tau) - xi v - g(x);  dx' = dv,  dv' = -xi dv - g'(x) dx
    (linearisation of the nondimensional motion, u = 0).
    """
    def f(t, x, v, dx, dv):
        g, k = restoring_force_and_stiffness(x, p.theta, p.alpha2, p.alpha3, p.b)
        return v, excitation(t, p) - p.xi * v - g, dv, -p.xi * dv - k * dx

    hh = 0.5 * h
    a = f(tau, x, v, dx, dv)
    b = f(tau + hh, x + hh * a[0], v + hh * a[1], dx + hh * a[2], dv + hh * a[3])
    c = f(tau + hh, x + hh * b[0], v + hh * b[1], dx + hh * b[2], dv + hh * b[3])
    d = f(tau + h, x + h * c[0], v + h * c[1], dx + h * c[2], dv + h * c[3])
    s = h / 6.0
    return (x + s * (a[0] + 2.0 * b[0] + 2.0 * c[0] + d[0]),
            v + s * (a[1] + 2.0 * b[1] + 2.0 * c[1] + d[1]),
            dx + s * (a[2] + 2.0 * b[2] + 2.0 * c[2] + d[2]),
            dv + s * (a[3] + 2.0 * b[3] + 2.0 * c[3] + d[3]))


def poincare_batch(plant: PlantBatch, periods: int, transient_periods: int = 0,
                   progress: Optional[Progress] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Stroboscopic map of M uncontrolled trusses: (x, x') at tau = 2 pi n / Omega.

    Returns (x, x'), each of shape (M, periods), for n = transient_periods + 1 ..
    transient_periods + periods (u = 0). The bifurcation diagram is x against the parameter
    that varies across the batch (gamma).
    """
    spp, h = plant.steps_per_period, plant.step_size
    x = plant.initial_state[:, 0].copy()
    v = plant.initial_state[:, 1].copy()
    xs = np.empty((len(plant), periods))
    vs = np.empty((len(plant), periods))
    k = 0
    total = transient_periods + periods
    for n in range(total):
        for _ in range(spp):
            x, v = rk4_step(k * h, x, v, 0.0, h, plant)
            k += 1
        if n >= transient_periods:
            xs[:, n - transient_periods] = x
            vs[:, n - transient_periods] = v
        if progress is not None:
            progress(n + 1, total)
    return xs, vs


def largest_lyapunov_batch(plant: PlantBatch, periods: int, transient_periods: int = 10,
                           progress: Optional[Progress] = None) -> np.ndarray:
    """Largest Lyapunov exponent per unit tau of M uncontrolled trusses, shape (M,).

    Benettin's method: ``transient_periods`` periods of RK4, then the truss with its
    variational equation (:func:`tangent_rk4_step`), the tangent vector (dx, dv) starting
    at (1, 0) and renormalised once per forcing period; lambda_1 = sum(log |(dx, dv)|) /
    (periods 2 pi / Omega).
    """
    spp, h = plant.steps_per_period, plant.step_size
    x = plant.initial_state[:, 0].copy()
    v = plant.initial_state[:, 1].copy()
    k = 0
    total = transient_periods + periods
    for n in range(transient_periods):
        for _ in range(spp):
            x, v = rk4_step(k * h, x, v, 0.0, h, plant)
            k += 1
        if progress is not None:
            progress(n + 1, total)
    dx = np.ones(len(plant))
    dv = np.zeros(len(plant))
    log_sum = np.zeros(len(plant))
    for n in range(periods):
        for _ in range(spp):
            x, v, dx, dv = tangent_rk4_step(k * h, x, v, dx, dv, h, plant)
            k += 1
        norm = np.hypot(dx, dv)
        log_sum += np.log(norm)
        dx = dx / norm
        dv = dv / norm
        if progress is not None:
            progress(transient_periods + n + 1, total)
    return log_sum / (periods * spp * h)


def largest_lyapunov_exponent(config: PlantConfig, periods: int,
                              transient_periods: int = 10) -> float:
    """Largest Lyapunov exponent per unit tau of one truss (:func:`largest_lyapunov_batch`)."""
    return float(largest_lyapunov_batch(PlantBatch.from_config(config, size=1), periods,
                                        transient_periods)[0])


def poincare_section(config: PlantConfig, periods: int,
                     transient_periods: int = 0) -> List[Tuple[float, float]]:
    """Stroboscopic map of one uncontrolled truss: (x, x') at tau = 2 pi n / Omega."""
    xs, vs = poincare_batch(PlantBatch.from_config(config, size=1), periods,
                            transient_periods)
    return [(float(a), float(b)) for a, b in zip(xs[0], vs[0])]
