"""Chaos indicators of the uncontrolled truss: largest Lyapunov exponent, Poincare section.

Each indicator is written once, for floats (one truss) and for arrays of shape (M,) (a
:class:`PlantBatch` of M parameter sets): :func:`_stroboscopic`, :func:`_benettin`; the
single-configuration functions run them in floats (the batch's arithmetic, without numpy's
cost per call on arrays of one). The plant is :func:`truss_plant.core.integrator.rk4_step`,
the variational equation uses :func:`truss_plant.core.model.restoring_force_and_stiffness`.
A truss whose state diverged (:func:`truss_plant.core.divergence.within_bound` fails for its
final state: a state beyond the bound overflows to inf and NaN within a step or two, and
stays there) has no Lyapunov exponent: NaN; its Poincare points are the NaN (or huge) states.
"""

import math
from typing import Callable, Iterator, List, Optional, Tuple

import numpy as np

from truss_plant.core.batch import PlantBatch
from truss_plant.core.divergence import within_bound
from truss_plant.core.integrator import rk4_step
from truss_plant.core.model import PlantConfig, excitation, restoring_force_and_stiffness

Progress = Callable[[int, int], None]


def tangent_rk4_step(tau: float, x, v, dx, dv, h: float, p):
    """Advance the truss and its variational equation by one RK4 step (floats or arrays).

    x' = v, v' = gamma sin(Omega tau) - xi v - g(x);  dx' = dv,  dv' = -xi dv - g'(x) dx
    (linearisation of the nondimensional motion, u = 0).

    Parameters
    ----------
    tau, h : float
        Time of the state and step size, in units of tau.
    x, v : float or ndarray
        State (x = X/L0, dx/dtau).
    dx, dv : float or ndarray
        Tangent vector.
    p : TrussParams or PlantBatch
        Truss parameters.

    Returns
    -------
    tuple
        (x, v, dx, dv) at tau + h.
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


def _stroboscopic(p, x, v, spp: int, h: float, periods: int, transient_periods: int,
                  progress: Optional[Progress] = None) -> Iterator[tuple]:
    """Yield (x, x') of the uncontrolled truss once per forcing period.

    At tau = 2 pi n / Omega for n = transient_periods + 1 .. transient_periods + periods,
    u = 0: floats (one truss, ``p`` a TrussParams) or arrays of shape (M,) (``p`` a
    PlantBatch), as :func:`rk4_step` takes them.
    """
    k = 0
    total = transient_periods + periods
    for n in range(total):
        for _ in range(spp):
            x, v = rk4_step(k * h, x, v, 0.0, h, p)
            k += 1
        if n >= transient_periods:
            yield x, v
        if progress is not None:
            progress(n + 1, total)


def _benettin(p, x, v, dx, dv, spp: int, h: float, periods: int, transient_periods: int,
              hypot: Callable, log: Callable, progress: Optional[Progress] = None):
    """Return the largest Lyapunov exponent lambda_1 by Benettin's method.

    Written once for floats (``math`` hypot and log) and arrays (``numpy``'s):
    ``transient_periods`` periods of RK4, then the truss with its variational equation
    (:func:`tangent_rk4_step`), the tangent vector (dx, dv) renormalised once per forcing
    period; lambda_1 = sum(log |(dx, dv)|) / (periods 2 pi / Omega). Returns (lambda_1,
    x, x') with the final state.
    """
    k = 0
    total = transient_periods + periods
    for n in range(transient_periods):
        for _ in range(spp):
            x, v = rk4_step(k * h, x, v, 0.0, h, p)
            k += 1
        if progress is not None:
            progress(n + 1, total)
    log_sum = 0.0 * dx                      # a float or an array, as the tangent vector
    for n in range(periods):
        for _ in range(spp):
            x, v, dx, dv = tangent_rk4_step(k * h, x, v, dx, dv, h, p)
            k += 1
        norm = hypot(dx, dv)
        log_sum += log(norm)
        dx = dx / norm
        dv = dv / norm
        if progress is not None:
            progress(transient_periods + n + 1, total)
    return log_sum / (periods * spp * h), x, v


def poincare_batch(plant: PlantBatch, periods: int, transient_periods: int = 0,
                   progress: Optional[Progress] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Return the stroboscopic map of M uncontrolled trusses: (x, x') at tau = 2 pi n / Omega.

    The bifurcation diagram is x against the parameter that varies across the batch (gamma).

    Parameters
    ----------
    plant : PlantBatch
        The M trusses (u = 0).
    periods : int
        Forcing periods 2 pi / Omega sampled, after the transient.
    transient_periods : int
        Forcing periods integrated first and not sampled.
    progress : callable, optional
        Called as ``progress(done, total)`` after each period.

    Returns
    -------
    tuple of ndarray
        (x, x'), each of shape (M, periods), for n = transient_periods + 1 ..
        transient_periods + periods.
    """
    xs = np.empty((len(plant), periods))
    vs = np.empty((len(plant), periods))
    with np.errstate(over='ignore', invalid='ignore'):     # a diverged truss: inf, NaN
        for j, (x, v) in enumerate(_stroboscopic(
                plant, plant.initial_state[:, 0].copy(), plant.initial_state[:, 1].copy(),
                plant.steps_per_period, plant.step_size, periods, transient_periods,
                progress)):
            xs[:, j] = x
            vs[:, j] = v
    return xs, vs


def largest_lyapunov_batch(plant: PlantBatch, periods: int, transient_periods: int = 10,
                           progress: Optional[Progress] = None) -> np.ndarray:
    """Return the largest Lyapunov exponent lambda_1 of each of M uncontrolled trusses.

    :func:`_benettin` in arrays, the tangent vector starting at (1, 0).

    Parameters
    ----------
    plant : PlantBatch
        The M trusses (u = 0).
    periods : int
        Forcing periods 2 pi / Omega over which the tangent vector grows.
    transient_periods : int
        Forcing periods integrated first, without the tangent vector.
    progress : callable, optional
        Called as ``progress(done, total)`` after each period.

    Returns
    -------
    ndarray
        lambda_1 per unit tau, shape (M,); NaN for a truss whose state diverged.
    """
    m = len(plant)
    with np.errstate(over='ignore', invalid='ignore', divide='ignore'):   # a diverged truss
        lle, x, v = _benettin(plant, plant.initial_state[:, 0].copy(),
                              plant.initial_state[:, 1].copy(), np.ones(m), np.zeros(m),
                              plant.steps_per_period, plant.step_size, periods,
                              transient_periods, np.hypot, np.log, progress)
    return np.where(within_bound(x, v), lle, np.nan)


def _one(config: PlantConfig) -> tuple:
    """Return (truss, x0, x0', steps per period, h) of one configuration, in floats."""
    x, v = config.initial_state
    return (config.truss, float(x), float(v), config.steps_for_periods(1),
            config.step_size)


def largest_lyapunov_exponent(config: PlantConfig, periods: int,
                              transient_periods: int = 10) -> float:
    """Return the largest Lyapunov exponent lambda_1 of one uncontrolled truss.

    :func:`_benettin` in floats: the arithmetic of :func:`largest_lyapunov_batch`.

    Parameters
    ----------
    config : PlantConfig
        The truss (u = 0).
    periods, transient_periods : int
        As for :func:`largest_lyapunov_batch`.

    Returns
    -------
    float
        lambda_1 per unit tau; NaN if the state diverged.
    """
    p, x, v, spp, h = _one(config)
    lle, x, v = _benettin(p, x, v, 1.0, 0.0, spp, h, periods, transient_periods, math.hypot,
                          math.log)
    return float(lle) if within_bound(x, v) else math.nan


def poincare_section(config: PlantConfig, periods: int,
                     transient_periods: int = 0) -> List[Tuple[float, float]]:
    """Return the stroboscopic map of one uncontrolled truss: (x, x') at tau = 2 pi n / Omega.

    In floats, bit for bit a row of :func:`poincare_batch`.

    Parameters
    ----------
    config : PlantConfig
        The truss (u = 0).
    periods, transient_periods : int
        As for :func:`poincare_batch`.

    Returns
    -------
    list of (float, float)
        (x, x') for n = transient_periods + 1 .. transient_periods + periods.
    """
    p, x, v, spp, h = _one(config)
    return list(_stroboscopic(p, x, v, spp, h, periods, transient_periods))
