"""TSK fuzzy inference on the combined tracking error s (the paper's fuzzy inference system).

Rules: "If s is S_r then d_hat_r = D_hat_r", r = 1..N. The sets S_r are triangles with their
peak at the centre C_r and feet at the neighbouring centres; the first and last sets are
trapezoids that stay at 1 beyond the outer centres. Neighbouring sets cross at the centres,
so the memberships sum to 1 and the normalised activations psi_r = w_r / sum(w) equal w_r.
"""

from typing import List, Sequence, Tuple

import numpy as np

from truss_runtime.params import strictly_increasing


def rule_interval(s, centers: Sequence[float]):
    """Return (r, w): the pair of rules that fire at s, with activations 1 - w and w.

    w = (s - C_r)/(C_r+1 - C_r) on [C_r, C_r+1); below C_1 only rule 1 fires (psi_1 = 1, the
    left trapezoid), from C_N on only rule N (psi_N = 1). The one definition of the
    activations for the scalar controller and the batch engine. A NaN s (a gain lambda so
    large that k0 e overflows) sorts after every centre, as in ``bisect`` and
    ``numpy.searchsorted``: r = N - 2 and w = NaN, so the force is NaN and the next state
    diverges (``truss_plant.core.divergence``); never an index past the centres.

    Parameters
    ----------
    s : float or ndarray
        Combined tracking error s = k1 e' + k0 e.
    centers : sequence of float
        Centres C_1 < ... < C_N of the fuzzy sets, N >= 2.

    Returns
    -------
    r : int or ndarray of int
        Index, counted from 0, of the left rule of the pair (an array like ``s``).
    w : float or ndarray
        Activation of rule r + 1, in [0, 1].
    """
    n = len(centers)
    if isinstance(s, np.ndarray):
        c = np.asarray(centers, dtype=float)
        r = np.searchsorted(c, s, side='right') - 1
        np.clip(r, 0, n - 2, out=r)
        w = (s - c[r]) / (c[r + 1] - c[r])
        return r, np.clip(w, 0.0, 1.0, out=w)
    return rule_pair(s, centers)


def rule_pair(s: float, centers) -> Tuple[int, float]:
    """Return (r, w) of :func:`rule_interval` for a float s, without a branch on s.

    r = #{j = 2 .. N-1 : not s < C_j} and w = (s - C_r)/(C_r+1 - C_r) held to [0, 1], which
    is rule_interval's piecewise value everywhere, bit for bit (but at s = -0.0 with C_1 =
    +0.0, where w is -0.0, not +0.0: equal numbers; the scalar core and the kernel both take
    this function, so they agree on the sign too): 0 and 0.0 up to C_1, N - 2 and 1.0 from
    C_N on (the quotient is exact at the centres, and rounding keeps it within [0, 1] between
    them), r = N - 2 and w = NaN for a NaN s. Written as selects so that the batch engine's
    kernel, which compiles this very function, keeps the scenarios' loop free of branches.

    Parameters
    ----------
    s : float
        Combined tracking error s = k1 e' + k0 e.
    centers : sequence of float
        Centres C_1 < ... < C_N, N >= 2.

    Returns
    -------
    tuple
        (r, w).
    """
    r = 0
    for j in range(1, len(centers) - 1):
        if not s < centers[j]:
            r += 1
    w = (s - centers[r]) / (centers[r + 1] - centers[r])
    return r, (0.0 if w < 0.0 else (1.0 if w > 1.0 else w))


def activations(s: float, centers: Sequence[float]) -> List[float]:
    """Return the normalised rule activations Psi(s) = [psi_1(s), ..., psi_N(s)].

    At most two neighbouring rules fire (:func:`rule_interval`); between C_r and C_{r+1} the
    activations are linear in s and sum to 1.

    Parameters
    ----------
    s : float
        Combined tracking error.
    centers : sequence of float
        Centres C_r of the fuzzy sets.

    Returns
    -------
    list of float
        psi_r for r = 1..N.
    """
    return pair_activations(*rule_interval(s, centers), len(centers))


def pair_activations(r: int, w: float, n: int) -> List[float]:
    """Return Psi of the pair (r, w) of :func:`rule_interval`: 1 - w at r, w at r + 1, else 0.

    Parameters
    ----------
    r : int
        Index of the left rule of the pair, counted from 0.
    w : float
        Activation of rule r + 1.
    n : int
        Number of rules N.

    Returns
    -------
    list of float
        psi_r for r = 1..N.
    """
    psi = [0.0] * n
    psi[r] = 1.0 - w
    psi[r + 1] = w
    return psi


def infer(psi: Sequence[float], outputs: Sequence[float]) -> float:
    """Return the TSK output d_hat(s) = D_hat^T Psi(s) (eq. dcvector).

    Parameters
    ----------
    psi : sequence of float
        Normalised activations Psi(s) (:func:`activations`).
    outputs : sequence of float
        Rule outputs D_hat_r, one per rule.

    Returns
    -------
    float
        The disturbance estimate d_hat.
    """
    return sum(p * d for p, d in zip(psi, outputs))


def check_centers(centers: Sequence[float]) -> bool:
    """Return whether the centres define a valid partition (at least two, strictly increasing)."""
    return len(centers) >= 2 and strictly_increasing(centers)
