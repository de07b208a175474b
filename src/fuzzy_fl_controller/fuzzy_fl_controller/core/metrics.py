"""Run metrics, computed the same way from an offline run or from a recorded log.

A run that diverged (its state left the bound of :mod:`truss_plant.core.divergence`) ended
there: its metrics are those of the samples before, with ``max_abs_error`` = inf, and say
so (:data:`DIVERGENCE_KEYS`: ``diverged``, ``diverged_tau``).
"""

import math
from typing import Dict, Optional, Sequence

import numpy as np

METRIC_KEYS = ('max_abs_error', 'rms_error', 'mean_error', 'rms_force', 'max_abs_force',
               'snap_through_count', 'x_final')
# whether the run diverged, and the tau of its first state beyond the bound (None if not)
DIVERGENCE_KEYS = ('diverged', 'diverged_tau')

# Theorem 1 / Corollary of the paper measured on a run (docs/theorem.md)
THEOREM_KEYS = ('epsilon', 'bound_x', 'bound_x_dot', 'max_abs_error_dot',
                'sampled_loop_residual', 'theorem_holds')


def snap_through_count(x: Sequence[float]) -> int:
    """Count the sign changes of x (each a crossing between the two stable wells).

    Parameters
    ----------
    x : sequence of float
        Displacement samples x = X/L0; zeros are skipped.

    Returns
    -------
    int
        The number of snap-throughs.
    """
    signs = np.sign(np.asarray(x, dtype=float))
    signs = signs[signs != 0.0]
    return int(np.count_nonzero(signs[1:] != signs[:-1]))


def compute_metrics(x: Sequence[float], force: Sequence[float], x_desired: float,
                    diverged_tau: Optional[float] = None) -> Dict[str, float]:
    """Compute the metrics of a run sampled at every plant step.

    Over the last half of the samples (index >= N // 2), with error e = x - x_d:
    max_abs_error, rms_error, mean_error, rms_force, max_abs_force. Over the whole run:
    snap_through_count. And x_final, the last sample of x. For a run that diverged, the
    samples are those before its state left the bound and max_abs_error is inf (the error
    is unbounded): never NaN or -inf posing as an error figure.

    Parameters
    ----------
    x, force : sequence of float
        Displacement x = X/L0 and nondimensional force u at each sample, equally long.
    x_desired : float
        Set point x_d.
    diverged_tau : float, optional
        The tau where the run diverged (``Trajectory.diverged_tau``); None if it did not.

    Returns
    -------
    dict
        The :data:`METRIC_KEYS` and :data:`DIVERGENCE_KEYS`.

    Raises
    ------
    ValueError
        If ``x`` is empty or ``x`` and ``force`` differ in length.
    """
    x = np.asarray(x, dtype=float)
    force = np.asarray(force, dtype=float)
    if x.size == 0 or x.shape != force.shape:
        raise ValueError(f'need equally long, non-empty x and force (got {x.size} and '
                         f'{force.size} samples)')
    half = x.size // 2
    e = x[half:] - x_desired
    u = force[half:]
    diverged = diverged_tau is not None
    return {
        'max_abs_error': math.inf if diverged else float(np.max(np.abs(e))),
        'rms_error': float(np.sqrt(np.mean(e * e))),
        'mean_error': float(np.mean(e)),
        'rms_force': float(np.sqrt(np.mean(u * u))),
        'max_abs_force': float(np.max(np.abs(u))),
        'snap_through_count': snap_through_count(x),
        'x_final': float(x[-1]),
        'diverged': diverged,
        'diverged_tau': float(diverged_tau) if diverged else None,
    }


def theorem_bounds(epsilon, lam):
    """Return the bounds of Theorem 1 for n = 2: |x~| <= eps/lambda^2, |x~'| <= 2 eps/lambda.

    zeta_0 = 1, zeta_1 = 2.

    Parameters
    ----------
    epsilon : float or ndarray
        Bound eps on |d - d_hat| (the batch engine streams one per scenario).
    lam : float or ndarray
        Bandwidth lambda.

    Returns
    -------
    tuple
        (bound on |x~|, bound on |x~'|).
    """
    with np.errstate(over='ignore'):         # lambda^2 beyond the floats: a bound of 0
        return epsilon / (lam * lam), 2.0 * epsilon / lam


def theorem_metrics(error: Sequence[float], error_dot: Sequence[float],
                    disturbance_error: Sequence[float], error_dynamics: Sequence[float],
                    lam: float) -> Dict[str, float]:
    """Measure Theorem 1 over the last half of a run (samples k >= N // 2).

    epsilon = max |d - d_hat|; bound_x, bound_x_dot = eps/lambda^2, 2 eps/lambda;
    max_abs_error_dot = max |x~'|; sampled_loop_residual = max |x~'' + k1 x~' + k0 x~ -
    (d - d_hat)| (zero in the continuous loop of the theorem; here the zero-order hold and
    the saturation); theorem_holds = max |x~| <= bound_x and max |x~'| <= bound_x_dot.

    Parameters
    ----------
    error, error_dot : sequence of float
        Tracking error x~ = x - x_d and x~' at every sample.
    disturbance_error : sequence of float
        d - d_hat at every sample: d the lumped disturbance, d_hat the estimate held from
        that sample on (FL: d_hat = 0, so epsilon is the Corollary's delta).
    error_dynamics : sequence of float
        x~'' + k1 x~' + k0 x~ with x~'' the plant's acceleration from that sample on (NaN
        where unknown, e.g. the last sample).
    lam : float
        Bandwidth lambda.

    Returns
    -------
    dict
        The :data:`THEOREM_KEYS`.
    """
    e = np.asarray(error, dtype=float)
    half = e.size // 2
    e_dot = np.asarray(error_dot, dtype=float)[half:]
    dd = np.asarray(disturbance_error, dtype=float)[half:]
    residual = np.asarray(error_dynamics, dtype=float)[half:] - dd
    epsilon = _max_abs(dd)
    bound_x, bound_x_dot = theorem_bounds(epsilon, lam)
    max_e, max_e_dot = float(np.max(np.abs(e[half:]))), _max_abs(e_dot)
    return {'epsilon': epsilon, 'bound_x': bound_x, 'bound_x_dot': bound_x_dot,
            'max_abs_error_dot': max_e_dot, 'sampled_loop_residual': _max_abs(residual),
            'theorem_holds': bool(max_e <= bound_x and max_e_dot <= bound_x_dot)}


def _max_abs(values: np.ndarray) -> float:
    """Return max |v| over the values that are not NaN, 0 if none (a one-sample run).

    The batch engine's streamed maximum, max(m, |v|) from m = 0, which keeps m at a NaN.
    """
    known = np.abs(values[~np.isnan(values)])
    return float(np.max(known)) if known.size else 0.0
