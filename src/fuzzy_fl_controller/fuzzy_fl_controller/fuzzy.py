"""TSK fuzzy inference on the combined tracking error s (the paper's fuzzy inference system).

Rules: "If s is S_r then d_hat_r = D_hat_r", r = 1..N. The sets S_r are triangles with their
peak at the centre C_r and feet at the neighbouring centres; the first and last sets are
trapezoids that stay at 1 beyond the outer centres. Neighbouring sets cross at the centres,
so the memberships sum to 1 and the normalised activations psi_r = w_r / sum(w) equal w_r.
"""

import bisect
from typing import List, Sequence

from truss_plant.parameters import strictly_increasing


def activations(s: float, centers: Sequence[float]) -> List[float]:
    """Normalised rule activations Psi(s) = [psi_1(s), ..., psi_N(s)].

    At most two neighbouring rules fire; between C_r and C_{r+1} the activations are linear
    in s and sum to 1.
    """
    n = len(centers)
    psi = [0.0] * n
    if s <= centers[0]:
        psi[0] = 1.0
    elif s >= centers[-1]:
        psi[-1] = 1.0
    else:
        r = bisect.bisect_right(centers, s) - 1
        weight = (s - centers[r]) / (centers[r + 1] - centers[r])
        psi[r] = 1.0 - weight
        psi[r + 1] = weight
    return psi


def infer(psi: Sequence[float], outputs: Sequence[float]) -> float:
    """TSK output d_hat(s) = D_hat^T Psi(s) (paper eq. dcvector)."""
    return sum(p * d for p, d in zip(psi, outputs))


def check_centers(centers: Sequence[float]) -> bool:
    """True if the centres define a valid partition (at least two, strictly increasing)."""
    return len(centers) >= 2 and strictly_increasing(centers)
