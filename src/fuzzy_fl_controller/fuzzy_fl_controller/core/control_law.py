"""The arithmetic of every built-in control law: the paper's FL laws and the peer laws.

The truss is written as x'' = f(x) + u + d (paper eq. system with n = 2 and b(x) = 1), with
the nominal model f_hat(x, x') = -xi x' - g_hat(x), g_hat the restoring force evaluated with
the estimates alpha2_hat, alpha3_hat. The excitation gamma sin(Omega tau) is not in f_hat; it
is part of the disturbance d.

* conventional FL (eq. lawfl):     u = -f_hat + x_d'' - k0 e - k1 e'
* fuzzy FL (eq. lawfuzzy):         u = -f_hat + x_d'' - k0 e - k1 e' - d_hat(s)
* gains (eq. binom, n = 2):        k = [k0, k1] = [lambda^2, 2 lambda]
* combined error:                  s = k1 e' + k0 e,   e = x - x_d
* adaptive fuzzy FL (beyond the paper): D_hat(0) = 0, dD_hat_r/dtau = vartheta s psi_r(s),
  integrated once per control sample (explicit Euler over the control period) and projected
  onto |D_hat_r| <= D_max.

The peer laws (beyond the paper, :mod:`fuzzy_fl_controller.core.laws.peers`):

* sliding mode, boundary layer (Slotine & Li 1991, ch. 7):
  u = -f_hat - lambda e' - kappa sat(s/phi), s = e' + lambda e;
* adaptive fuzzy sliding mode: the same minus d_hat(s), adapted as above on this s;
* PID: u = -kp e - kd e' - ki I, I <- clamp(I + e T_c, -I_max, I_max) after each sample.

The arithmetic of the laws is written once, in the module functions below (:func:`gains`,
:func:`combined_error`, :func:`nominal_dynamics`, :func:`feedback_force`, :func:`saturate`,
:func:`adapt`,
:func:`sliding_surface`, :func:`switching_term`, :func:`sliding_force`, :func:`pid_force`,
:func:`integrate_error`), on floats or numpy arrays alike: the laws of
:mod:`fuzzy_fl_controller.core.laws` call them with the floats of one controller, the batch
kernel compiles the very same functions.
"""

import numpy as np

from truss_plant.core.model import restoring_force


def gains(lam):
    """Return the gains k = [k0, k1] = [lambda^2, 2 lambda] (eq. binom, n = 2).

    The binomial coefficients c_i lambda^(n-i): both poles of the error dynamics at -lambda.

    Parameters
    ----------
    lam : float or ndarray
        Bandwidth lambda > 0.

    Returns
    -------
    tuple
        (k0, k1).
    """
    return lam * lam, 2.0 * lam


def nominal_dynamics(x, x_dot, xi_hat, theta_hat, alpha2_hat, alpha3_hat, b_hat):
    """Return the nominal model f_hat(x, x') = -xi_hat x' - g_hat(x).

    g_hat is :func:`truss_plant.core.model.restoring_force` with the estimates; the
    excitation is not in f_hat (it is part of the disturbance d).

    Parameters
    ----------
    x, x_dot : float or ndarray
        Sampled state (x = X/L0, dx/dtau).
    xi_hat, theta_hat, alpha2_hat, alpha3_hat, b_hat : float or ndarray
        Estimates of the truss parameters.

    Returns
    -------
    float or ndarray
        f_hat.
    """
    return -xi_hat * x_dot - restoring_force(x, theta_hat, alpha2_hat, alpha3_hat, b_hat)


def feedback_force(f_hat, error, error_dot, k0, k1, d_hat):
    """Return the feedback-linearising force u = -f_hat + x_d'' - k0 e - k1 e' - d_hat.

    Eq. lawfuzzy; eq. lawfl with d_hat = 0. x_d'' = 0 (a constant set point).

    Parameters
    ----------
    f_hat : float or ndarray
        Nominal model f_hat(x, x') (:func:`nominal_dynamics`).
    error, error_dot : float or ndarray
        Tracking error e = x - x_d and its derivative e'.
    k0, k1 : float or ndarray
        Gains (:func:`gains`).
    d_hat : float or ndarray
        Fuzzy disturbance estimate (0 for conventional FL).

    Returns
    -------
    float or ndarray
        The nondimensional control force u, before saturation.
    """
    return -f_hat - k0 * error - k1 * error_dot - d_hat


def error_dynamics(error_ddot, error, error_dot, k0, k1):
    """Return the error dynamics x~'' + k1 x~' + k0 x~ of the closed loop.

    Zero under the FL law with a perfect model (eq. cl); d - d_hat with the fuzzy
    compensation in the continuous loop (eq. clwd).

    Parameters
    ----------
    error_ddot, error, error_dot : float or ndarray
        Tracking error x~ = x - x_d and its first two derivatives in tau.
    k0, k1 : float or ndarray
        Gains (:func:`gains`).

    Returns
    -------
    float or ndarray
        x~'' + k1 x~' + k0 x~.
    """
    return error_ddot + k1 * error_dot + k0 * error


def saturate(value, limit):
    """Return min(max(value, -limit), limit): the force saturation and the projection of D_hat.

    Parameters
    ----------
    value, limit : float or ndarray
        The value and its bound (limit > 0).

    Returns
    -------
    float or ndarray
        ``value`` clipped to [-limit, limit].
    """
    if isinstance(value, np.ndarray) or isinstance(limit, np.ndarray):
        return np.minimum(np.maximum(value, -limit), limit)
    return min(max(value, -limit), limit)


def adapt(outputs, rate, s, psi, bound):
    """Return the rule outputs after one adaptation step.

    D_hat_r <- proj(D_hat_r + T_c vartheta s psi_r), the projection onto |D_hat_r| <= D_max:
    explicit Euler of dD_hat_r/dtau = vartheta s psi_r over one control period T_c.

    Parameters
    ----------
    outputs : float or ndarray
        Rule outputs D_hat_r.
    rate : float or ndarray
        T_c vartheta.
    s : float or ndarray
        The law's combined error (s = k1 e' + k0 e for ``adaptive``, s = e' + lambda e for
        ``fuzzy_smc``).
    psi : float or ndarray
        Normalised activations psi_r(s), like ``outputs``.
    bound : float or ndarray
        D_max.

    Returns
    -------
    float or ndarray
        The new D_hat_r.
    """
    return saturate(outputs + rate * s * psi, bound)


def combined_error(error, error_dot, k0, k1):
    """Return the combined tracking error s = k1 e' + k0 e of the FL laws (the paper's s).

    Parameters
    ----------
    error, error_dot : float or ndarray
        Tracking error e = x - x_d and its derivative e'.
    k0, k1 : float or ndarray
        Gains (:func:`gains`).

    Returns
    -------
    float or ndarray
        s, the input of the fuzzy inference.
    """
    return k1 * error_dot + k0 * error


def sliding_surface(error, error_dot, lam):
    """Return the sliding variable s = e' + lambda e of the smc laws (Slotine & Li, ch. 7).

    The surface s = 0 of a second-order system, n = 2: e decays as exp(-lambda tau) on it.

    Parameters
    ----------
    error, error_dot : float or ndarray
        Tracking error e = x - x_d and its derivative e'.
    lam : float or ndarray
        Bandwidth lambda > 0 (the shared ``lambda``).

    Returns
    -------
    float or ndarray
        s, nondimensional like e'.
    """
    return error_dot + lam * error


def boundary_sat(value):
    """Return sat(v) = max(-1, min(1, v)), the boundary layer's switching function.

    Computed as ``saturate(value, 1.0)``, so a NaN stays NaN (the force of a diverged state is
    then non-finite, as in the FL laws, and the safety layer answers it).

    Parameters
    ----------
    value : float or ndarray
        v = s / phi.

    Returns
    -------
    float or ndarray
        v clipped to [-1, 1].
    """
    return saturate(value, 1.0)


def switching_term(s, gain, layer):
    """Return the switching term kappa sat(s / phi) of the smc laws (Slotine & Li, sec. 7.2).

    Parameters
    ----------
    s : float or ndarray
        Sliding variable (:func:`sliding_surface`).
    gain : float or ndarray
        Switching gain kappa > 0 (nondimensional force).
    layer : float or ndarray
        Boundary layer thickness phi > 0 (in units of s).

    Returns
    -------
    float or ndarray
        kappa sat(s / phi), in [-kappa, kappa].
    """
    return gain * boundary_sat(s / layer)


def sliding_force(f_hat, error_dot, lam, d_hat, switching):
    """Return the sliding-mode force u = -f_hat + x_d'' - lambda e' - d_hat - kappa sat(s/phi).

    Slotine & Li's u = u_hat - k sat(s/phi), u_hat = -f_hat + x_d'' - lambda e' (x_d'' = 0, a
    constant set point), with the fuzzy estimate d_hat (mode fuzzy_smc; 0 for smc).

    Parameters
    ----------
    f_hat : float or ndarray
        Nominal model f_hat(x, x') (:func:`nominal_dynamics`).
    error_dot : float or ndarray
        e' = x' - x_d'.
    lam : float or ndarray
        Bandwidth lambda.
    d_hat : float or ndarray
        Fuzzy disturbance estimate d_hat(s) (0 for smc).
    switching : float or ndarray
        kappa sat(s / phi) (:func:`switching_term`).

    Returns
    -------
    float or ndarray
        The nondimensional control force u, before saturation.
    """
    return -f_hat - lam * error_dot - d_hat - switching


def pid_surface(error, error_dot, kp, kd):
    """Return the combined error s = kd e' + kp e that the pid law reports.

    The PD part of the pid force (the FL laws' s = k1 e' + k0 e when kp = k0, kd = k1).

    Parameters
    ----------
    error, error_dot : float or ndarray
        Tracking error e and its derivative e'.
    kp, kd : float or ndarray
        Proportional and derivative gains.

    Returns
    -------
    float or ndarray
        s.
    """
    return kd * error_dot + kp * error


def pid_force(error, error_dot, integral, kp, kd, ki):
    """Return the PID force u = -kp e - kd e' - ki I (no model inside).

    Parameters
    ----------
    error, error_dot : float or ndarray
        Tracking error e and its derivative e'.
    integral : float or ndarray
        I, the integral of e over tau up to this control instant (:func:`integrate_error`).
    kp, kd, ki : float or ndarray
        Gains >= 0.

    Returns
    -------
    float or ndarray
        The nondimensional control force u, before saturation.
    """
    return -kp * error - kd * error_dot - ki * integral


def integrate_error(integral, error, period, limit):
    """Return the integral after one control instant: I <- clamp(I + e T_c, -I_max, I_max).

    Explicit Euler of dI/dtau = e over one control period T_c (zero-order hold), with the
    anti-windup clamp |I| <= I_max (``pid.integral_limit``).

    Parameters
    ----------
    integral : float or ndarray
        I before the update.
    error : float or ndarray
        e at this control instant.
    period : float or ndarray
        Control period T_c = pi / (control_rate_factor Omega), in units of tau.
    limit : float or ndarray
        I_max > 0.

    Returns
    -------
    float or ndarray
        The new I.
    """
    return saturate(integral + error * period, limit)
