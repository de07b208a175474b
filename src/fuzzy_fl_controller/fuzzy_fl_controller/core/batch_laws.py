"""One control instant of one scenario, per built-in law, as the batch kernel compiles it.

:func:`batch_kernel.compiled_kernel` compiles these helpers with the functions they call
(``register_jitable``); they are plain Python on floats too. Each computes what the law's
``step`` in :mod:`fuzzy_fl_controller.core.laws` computes, with the same functions of
:mod:`fuzzy_fl_controller.core.control_law` in the same order, so the batch reproduces the
scalar core to the last bit: the rule outputs are the scenario's row ``d_row`` of the
kernel's matrix D_hat (adapted in place where the law adapts), the fuzzy estimate
d_hat = (1 - w) D_hat_r + w D_hat_r+1 of the pair (r, w) that fires (:func:`fuzzy.infer` of
:func:`fuzzy.pair_activations`: the other activations are 0). Each returns the force before
saturation and what the law reports as d_hat. Nothing here imports rclpy.
"""

from fuzzy_fl_controller.core import fuzzy
from fuzzy_fl_controller.core.control_law import (
    adapt,
    combined_error,
    feedback_force,
    gains,
    integrate_error,
    pid_force,
    sliding_force,
    sliding_surface,
    switching_term,
)


def fuzzy_pair(s, d_row, centers):
    """Return (r, w, d_hat): the rules that fire at s and d_hat = D_hat^T Psi(s) on ``d_row``.

    Parameters
    ----------
    s : float
        The law's combined error (sliding variable).
    d_row : ndarray
        The scenario's rule outputs D_hat_r, one per centre.
    centers : ndarray
        The centres C_r.

    Returns
    -------
    tuple
        (r, w, d_hat) with (r, w) of :func:`fuzzy.rule_pair`.
    """
    r, w = fuzzy.rule_pair(s, centers)
    psi_lo = 1.0 - w
    return r, w, psi_lo * d_row[r] + w * d_row[r + 1]


def adapt_pair(d_row, r, w, s, rate, bound):
    """Adapt the two rules that fired, in place: :func:`laws.paper.adapt_fired` on ``d_row``.

    D_hat_j <- proj(D_hat_j + T_c vartheta s psi_j) onto |D_hat_j| <= D_max, j = r, r + 1,
    psi_r = 1 - w, psi_r+1 = w (``rate`` = T_c vartheta, ``bound`` = D_max).
    """
    d_row[r] = adapt(d_row[r], rate, s, 1.0 - w, bound)
    d_row[r + 1] = adapt(d_row[r + 1], rate, s, w, bound)


def paper_step(feedback, adaptive, error, error_dot, lam, f_hat, d_row, centers, rate, bound):
    """Return (u, d_hat) of modes off, fl, fuzzy, adaptive (:class:`laws.paper.PaperLaw`).

    s = k1 e' + k0 e, (k0, k1) = (lambda^2, 2 lambda); u = -f_hat - k0 e - k1 e' - d_hat(s)
    (eq. lawfuzzy; ``feedback`` False: u = 0); ``adaptive``: D_hat adapted after the force.

    Parameters
    ----------
    feedback, adaptive : bool
        Not off; adaptive.
    error, error_dot : float
        e = x - x_d, e' = x' - x_d'.
    lam : float
        lambda.
    f_hat : float
        Nominal model f_hat(x, x').
    d_row : ndarray
        The scenario's D_hat (the configured outputs in fuzzy, zeros in off and fl).
    centers : ndarray
        C_r.
    rate, bound : float
        T_c vartheta and D_max.

    Returns
    -------
    tuple
        (u before saturation, d_hat).
    """
    k0, k1 = gains(lam)
    s = combined_error(error, error_dot, k0, k1)
    r, w, d_hat = fuzzy_pair(s, d_row, centers)
    u = feedback_force(f_hat, error, error_dot, k0, k1, d_hat) if feedback else 0.0
    if adaptive:
        adapt_pair(d_row, r, w, s, rate, bound)
    return u, d_hat


def sliding_step(adaptive, error, error_dot, lam, f_hat, gain, layer, d_row, centers, rate,
                 bound):
    """Return (u, d_hat) of modes smc and fuzzy_smc (:class:`laws.peers.SlidingMode`).

    s = e' + lambda e; u = -f_hat - lambda e' - d_hat(s) - kappa sat(s/phi), d_hat = 0 for smc;
    ``adaptive`` (fuzzy_smc): D_hat adapted on this s after the force.

    Parameters
    ----------
    adaptive : bool
        fuzzy_smc.
    error, error_dot : float
        e, e'.
    lam : float
        lambda.
    f_hat : float
        Nominal model f_hat(x, x').
    gain, layer : float
        kappa and phi.
    d_row : ndarray
        The scenario's D_hat (D_hat(0) = 0).
    centers : ndarray
        C_r.
    rate, bound : float
        T_c vartheta and D_max.

    Returns
    -------
    tuple
        (u before saturation, d_hat).
    """
    s = sliding_surface(error, error_dot, lam)
    r, w, d_hat = fuzzy_pair(s, d_row, centers)
    if not adaptive:
        d_hat = 0.0
    u = sliding_force(f_hat, error_dot, lam, d_hat, switching_term(s, gain, layer))
    if adaptive:
        adapt_pair(d_row, r, w, s, rate, bound)
    return u, d_hat


def pid_step(error, error_dot, integral, kp, kd, ki, period, limit):
    """Return (u, I after the instant) of mode pid (:class:`laws.peers.Pid`).

    u = -kp e - kd e' - ki I with the I before the update, then I <- clamp(I + e T_c, +-I_max).

    Parameters
    ----------
    error, error_dot : float
        e, e'.
    integral : float
        I before this instant.
    kp, kd, ki : float
        Gains.
    period : float
        T_c.
    limit : float
        I_max.

    Returns
    -------
    tuple
        (u before saturation, the new I).
    """
    u = pid_force(error, error_dot, integral, kp, kd, ki)
    return u, integrate_error(integral, error, period, limit)
