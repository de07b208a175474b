"""Theorem 1 and its Corollary over the plants of a Monte Carlo sweep.

From the keys of ``metrics.THEOREM_KEYS`` (docs/theorem.md).
"""

from typing import Sequence

import numpy as np

from truss_studies.sweep.table import column


def theorem_summary(paths: Sequence[str], modes: Sequence[str], n: int) -> dict:
    """Summarize Theorem 1 and the Corollary over the ``n`` scenarios of the batch files ``paths``.

    Parameters
    ----------
    paths : sequence of str
        The batch files, ``n`` scenarios x ``modes``, scenario-major.
    modes : sequence of str
        The control modes of each scenario, in the order of the rows.
    n : int
        The number of scenarios.

    Returns
    -------
    dict
        ``per_mode``: per mode the fraction of plants where the bound of Theorem 1 holds
        (``theorem_holds_fraction``: |x~| <= epsilon/lambda^2 and |x~'| <= 2 epsilon/lambda
        over the last half), the medians of epsilon = max |d - d_hat| and of the bound
        epsilon/lambda^2, and the largest ``sampled_loop_residual``. With mode 'fl' among
        ``modes``, ``corollary_against_fl``: per compensated mode the fractions of plants
        where its epsilon is below FL's delta and where its max |x~| is below FL's (same
        plant).
    """
    def c(name: str) -> np.ndarray:                 # (scenarios, modes), one at a time
        return column(paths, name).reshape(n, len(modes))

    out = {'per_mode': {m: {} for m in modes}}
    for key, name, reduce in (('theorem_holds_fraction', 'theorem_holds', np.mean),
                              ('epsilon_median', 'epsilon', np.median),
                              ('bound_x_median', 'bound_x', np.median),
                              ('sampled_loop_residual_max', 'sampled_loop_residual', np.max)):
        values = c(name)
        for j, m in enumerate(modes):
            out['per_mode'][m][key] = float(reduce(values[:, j]))
    if 'fl' in modes:
        fl = list(modes).index('fl')
        eps, err = c('epsilon'), c('max_abs_error')
        out['corollary_against_fl'] = {
            m: {'epsilon_below_delta_fraction': float(np.mean(eps[:, j] < eps[:, fl])),
                'error_below_fl_fraction': float(np.mean(err[:, j] < err[:, fl]))}
            for j, m in enumerate(modes) if m not in ('fl', 'off')}
    return out
