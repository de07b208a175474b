"""Run metrics, computed the same way from an offline run or from a recorded log."""

from typing import Dict, Sequence

import numpy as np

METRIC_KEYS = ('max_abs_error', 'rms_error', 'mean_error', 'rms_force', 'max_abs_force',
               'snap_through_count', 'x_final')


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
