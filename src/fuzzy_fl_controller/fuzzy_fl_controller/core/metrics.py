"""Run metrics, computed the same way from an offline run or from a recorded log."""

from typing import Dict, Sequence

import numpy as np

METRIC_KEYS = ('max_abs_error', 'rms_error', 'mean_error', 'rms_force', 'max_abs_force',
               'snap_through_count', 'x_final')

# Theorem 1 / Corollary of the paper measured on a run (docs/theorem.md)
THEOREM_KEYS = ('epsilon', 'bound_x', 'bound_x_dot', 'max_abs_error_dot',
                'sampled_loop_residual', 'theorem_holds')


def snap_through_count(x: Sequence[float]) -> int:
    """Number of sign changes of x (each is a crossing between the two stable wells)."""
    signs = np.sign(np.asarray(x, dtype=float))
    signs = signs[signs != 0.0]
    return int(np.count_nonzero(signs[1:] != signs[:-1]))


def compute_metrics(x: Sequence[float], force: Sequence[float],
                    x_desired: float) -> Dict[str, float]:
    """Metrics of a run sampled at every plant step.

    Over the last half of the samples (index >= N // 2), with error e = x - x_d:
    max_abs_error, rms_error, mean_error, rms_force, max_abs_force. Over the whole run:
    snap_through_count. And x_final, the last sample of x.
    """
    x = np.asarray(x, dtype=float)
    force = np.asarray(force, dtype=float)
    if x.size == 0 or x.shape != force.shape:
        raise ValueError(f'need equally long, non-empty x and force (got {x.size} and '
                         f'{force.size} samples)')
    half = x.size // 2
    e = x[half:] - x_desired
    u = force[half:]
    return {
        'max_abs_error': float(np.max(np.abs(e))),
        'rms_error': float(np.sqrt(np.mean(e * e))),
        'mean_error': float(np.mean(e)),
        'rms_force': float(np.sqrt(np.mean(u * u))),
        'max_abs_force': float(np.max(np.abs(u))),
        'snap_through_count': snap_through_count(x),
        'x_final': float(x[-1]),
    }


def theorem_bounds(epsilon, lam):
    """Theorem 1 for n = 2 (zeta_0 = 1, zeta_1 = 2): |x~| <= eps/lambda^2, |x~'| <= 2 eps/lambda.

    Floats or arrays (the batch engine streams epsilon per scenario).
    """
    return epsilon / (lam * lam), 2.0 * epsilon / lam


def theorem_metrics(error: Sequence[float], error_dot: Sequence[float],
                    disturbance_error: Sequence[float], error_dynamics: Sequence[float],
                    lam: float) -> Dict[str, float]:
    """Theorem 1 measured over the last half of a run (samples k >= N // 2).

    ``disturbance_error`` = d - d_hat at every sample (d the lumped disturbance, d_hat the
    estimate held from that sample on; FL: d_hat = 0, so epsilon is the Corollary's delta);
    ``error_dynamics`` = x~'' + k1 x~' + k0 x~ with x~'' the plant's acceleration from that
    sample on (NaN where unknown, e.g. the last sample). epsilon = max |d - d_hat|; bound_x,
    bound_x_dot = eps/lambda^2, 2 eps/lambda; max_abs_error_dot = max |x~'|;
    sampled_loop_residual = max |x~'' + k1 x~' + k0 x~ - (d - d_hat)| (zero in the
    continuous loop of the theorem; here the zero-order hold and the saturation);
    theorem_holds = max |x~| <= bound_x and max |x~'| <= bound_x_dot.
    """
    e = np.asarray(error, dtype=float)
    half = e.size // 2
    e_dot = np.asarray(error_dot, dtype=float)[half:]
    dd = np.asarray(disturbance_error, dtype=float)[half:]
    residual = np.asarray(error_dynamics, dtype=float)[half:] - dd
    epsilon = float(np.max(np.abs(dd)))
    bound_x, bound_x_dot = theorem_bounds(epsilon, lam)
    max_e, max_e_dot = float(np.max(np.abs(e[half:]))), float(np.max(np.abs(e_dot)))
    return {'epsilon': epsilon, 'bound_x': bound_x, 'bound_x_dot': bound_x_dot,
            'max_abs_error_dot': max_e_dot,
            'sampled_loop_residual': float(np.nanmax(np.abs(residual))),
            'theorem_holds': bool(max_e <= bound_x and max_e_dot <= bound_x_dot)}
