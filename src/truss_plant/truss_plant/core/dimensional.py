"""The paper's dimensional truss: its Table 1 constants and the restoring term of eq. motion2.

Kept beside :mod:`truss_plant.core.model` to check the nondimensional g(x) against the
dimensional equation of motion as the paper prints it, term by term (the printed
nondimensional eq. motion3 has a sign error in its r^2 term; see that module).
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class MaterialParams:
    """Dimensional SMA constants of the paper's Table 1 (a1 in MPa/K, a2, a3 in MPa, K)."""

    a1: float = 523.29
    a2: float = 1.868e7
    a3: float = 2.186e9
    t_m: float = 288.0
    t_a: float = 364.3


def dimensional_restoring_force(big_x: float, temperature: float, area: float, l0: float,
                                big_b: float, mat: MaterialParams) -> float:
    """Return the dimensional restoring term of eq. motion2, with its six bracketed terms.

    (2 A / L0) X {...}, the bracket written term by term as the paper prints it; divided by
    m L0 omega0^2 it is :func:`restoring_force`.

    Parameters
    ----------
    big_x, temperature, area, l0, big_b : float
        Displacement X, temperature T (K), bar cross-section A, bar length L0 and horizontal
        bar projection B (X, L0 and B in one unit of length).
    mat : MaterialParams
        SMA constants a1, a2, a3, T_M.

    Returns
    -------
    float
        R(X) of m X'' + c X' + R(X) = P0 sin(w t): the unit of A times that of a2.
    """
    a1t = mat.a1 * (temperature - mat.t_m)
    a2, a3 = mat.a2, mat.a3
    q = big_x * big_x + big_b * big_b
    bracket = ((a1t - 3 * a2 + 5 * a3)
               + (-a1t + a2 - a3) * l0 * q ** -0.5
               + (3 * a2 - 10 * a3) * q ** 0.5 / l0
               + (-a2 + 10 * a3) * q / l0 ** 2
               - 5 * a3 * q ** 1.5 / l0 ** 3
               + a3 * q ** 2 / l0 ** 4)
    return 2.0 * area / l0 * big_x * bracket
