"""Feedback linearization with optional TSK fuzzy compensation (the paper's controller).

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

The arithmetic of the law is written once, in the module functions below (:func:`gains`,
:func:`nominal_dynamics`, :func:`feedback_force`, :func:`saturate`, :func:`adapt`), on floats
or numpy arrays alike: :class:`FuzzyFeedbackLinearization` calls them with the floats of one
controller, the batch engine with arrays of M controllers.
"""

from dataclasses import dataclass
import math
from typing import List, Optional, Sequence, Tuple

import numpy as np

from fuzzy_fl_controller.core import fuzzy
from truss_plant.core.model import restoring_force
from truss_runtime.params import DOUBLE, DOUBLE_ARRAY, STRING, ParameterError, ParamSpec, validate
from truss_runtime.timing import CONTROL_RATE_FACTOR

MODES = ('off', 'fl', 'fuzzy', 'adaptive')

PAPER_CENTERS = [-0.1, -0.05, -0.002, 0.002, 0.05, 0.1]
DEFAULT_OUTPUTS = [-0.05, -0.04, -0.025, 0.025, 0.04, 0.05]

CONTROLLER_PARAMS = [
    ParamSpec('mode', STRING, 'fuzzy', "Control law: 'off' (u = 0), 'fl' (feedback "
              "linearization), 'fuzzy' (FL + TSK compensation), 'adaptive' (FL + adaptive TSK).",
              choices=MODES),
    ParamSpec('lambda', DOUBLE, 0.6, 'Bandwidth lambda; gains k0 = lambda^2, k1 = 2 lambda.',
              minimum=0.0, exclusive_minimum=True, symbol='λ'),
    ParamSpec('alpha2_hat', DOUBLE, 1.0e2, 'Estimate of alpha2 used in f_hat.',
              minimum=0.0, read_only=True, symbol='α̂2'),
    ParamSpec('alpha3_hat', DOUBLE, 1.15e4, 'Estimate of alpha3 used in f_hat.',
              minimum=0.0, read_only=True, symbol='α̂3'),
    ParamSpec('theta', DOUBLE, 0.69, 'Estimate of theta = T/T_M used in f_hat.',
              minimum=0.0, exclusive_minimum=True, read_only=True, symbol='θ̂'),
    ParamSpec('b', DOUBLE, 0.866, 'Estimate of b = B/L0 used in f_hat.',
              minimum=0.0, maximum=1.0, exclusive_minimum=True, read_only=True, symbol='b̂'),
    ParamSpec('xi', DOUBLE, 0.05, 'Estimate of the damping xi used in f_hat.',
              minimum=0.0, read_only=True, symbol='ξ̂'),
    ParamSpec('omega', DOUBLE, 0.5, 'Forcing frequency Omega; sets the control period '
              'pi/(control_rate_factor Omega). Not used in f_hat.',
              minimum=0.0, exclusive_minimum=True, read_only=True, symbol='Ω'),
    ParamSpec('x_desired', DOUBLE_ARRAY, [0.68, 0.0], 'Set point [x_d, dx_d/dtau] '
              '(x_d\'\' = 0).', length=2, read_only=True, symbol='x_d'),
    CONTROL_RATE_FACTOR,
    ParamSpec('fuzzy_centers', DOUBLE_ARRAY, PAPER_CENTERS, 'Centres C_r of the fuzzy sets '
              'on s (trapezoids at the borders, triangles inside).', min_length=2,
              check=fuzzy.check_centers, check_text='strictly increasing',
              read_only=True, symbol='C'),
    ParamSpec('fuzzy_outputs', DOUBLE_ARRAY, DEFAULT_OUTPUTS, "Rule outputs D_hat_r "
              "(mode 'fuzzy'); one per centre.", symbol='D̂'),
    ParamSpec('adaptation_rate', DOUBLE, 50.0, "Adaptation gain vartheta of "
              "dD_hat_r/dtau = vartheta s psi_r (mode 'adaptive').",
              minimum=0.0, symbol='ϑ'),
    ParamSpec('output_bound', DOUBLE, 0.05, "Projection bound D_max: |D_hat_r| <= D_max "
              "(mode 'adaptive').", minimum=0.0, exclusive_minimum=True, symbol='D̂max'),
    ParamSpec('force_limit', DOUBLE, 10.0, 'Saturation |u| <= force_limit of the published '
              'force.', minimum=0.0, exclusive_minimum=True, symbol='u_max'),
]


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
        Combined tracking error s = k1 e' + k0 e.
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


@dataclass(frozen=True)
class ControllerConfig:
    """Validated controller parameters (names as the ROS parameters)."""

    mode: str
    lam: float
    alpha2_hat: float
    alpha3_hat: float
    theta: float
    b: float
    xi: float
    omega: float
    x_desired: Tuple[float, float]
    control_rate_factor: float
    fuzzy_centers: Tuple[float, ...]
    fuzzy_outputs: Tuple[float, ...]
    adaptation_rate: float
    output_bound: float
    force_limit: float

    @property
    def control_period(self) -> float:
        """Control sample period pi / (control_rate_factor Omega) in units of tau."""
        return math.pi / (self.control_rate_factor * self.omega)

    @classmethod
    def from_dict(cls, values: dict) -> 'ControllerConfig':
        """Build a configuration from a ``fuzzy_fl_controller`` parameter dict.

        Parameters
        ----------
        values : dict
            Parameters named in :data:`CONTROLLER_PARAMS`; missing ones take their defaults.

        Returns
        -------
        ControllerConfig

        Raises
        ------
        ParameterError
            For a value of the wrong type or out of range, or not one fuzzy output per centre.
        """
        v = validate(CONTROLLER_PARAMS, values, owner='fuzzy_fl_controller')
        if len(v['fuzzy_outputs']) != len(v['fuzzy_centers']):
            raise ParameterError('fuzzy_outputs', v['fuzzy_outputs'],
                                 f"one output per centre ({len(v['fuzzy_centers'])} values, "
                                 'as many as fuzzy_centers)')
        args = {k: v[k] for k in v if k != 'lambda'}
        args.update(lam=v['lambda'], x_desired=tuple(v['x_desired']),
                    fuzzy_centers=tuple(v['fuzzy_centers']),
                    fuzzy_outputs=tuple(v['fuzzy_outputs']))
        return cls(**args)

    def as_dict(self) -> dict:
        """Return the ROS parameter dict this configuration was built from."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != 'lam'}
        d['lambda'] = self.lam
        for k in ('x_desired', 'fuzzy_centers', 'fuzzy_outputs'):
            d[k] = list(d[k])
        return d


@dataclass(frozen=True)
class ControlOutput:
    """Everything one control sample computed (the controller status message's content)."""

    force: float
    force_unsaturated: float
    saturated: bool
    error: float
    error_dot: float
    s: float
    disturbance_estimate: float
    activations: List[float]
    rule_outputs: List[float]
    fault: str = ''           # why this is the safe command (see fuzzy_fl_controller.core.safety)


class FuzzyFeedbackLinearization:
    """Sampled controller: call :meth:`compute` once per control sample.

    Holds the adaptive rule outputs as state; they start at zero (D_hat(0) = 0) and are
    kept across mode switches.
    """

    def __init__(self, config: ControllerConfig):
        self.config = config
        self.adaptive_outputs = [0.0] * len(config.fuzzy_centers)

    @classmethod
    def from_dict(cls, values: Optional[dict] = None) -> 'FuzzyFeedbackLinearization':
        """Build a controller from a parameter dict (defaults are the paper's case).

        Parameters
        ----------
        values : dict, optional
            As for :meth:`ControllerConfig.from_dict`.

        Returns
        -------
        FuzzyFeedbackLinearization
            With D_hat(0) = 0.
        """
        return cls(ControllerConfig.from_dict(values or {}))

    def reconfigure(self, **changes) -> None:
        """Apply validated changes; the adaptive rule outputs are kept.

        Parameters
        ----------
        **changes
            New values, keyed by ROS parameter name.

        Raises
        ------
        ParameterError
            If the changed configuration is invalid; the configuration is then unchanged.
        """
        merged = self.config.as_dict()
        merged.update(changes)
        self.config = ControllerConfig.from_dict(merged)

    def nominal_dynamics(self, x: float, x_dot: float) -> float:
        """Return f_hat(x, x') of :func:`nominal_dynamics` with this controller's estimates."""
        c = self.config
        return nominal_dynamics(x, x_dot, c.xi, c.theta, c.alpha2_hat, c.alpha3_hat, c.b)

    def rule_outputs(self) -> Sequence[float]:
        """Return the rule outputs D_hat in use for the current mode (zeros for off and fl)."""
        if self.config.mode == 'adaptive':
            return self.adaptive_outputs
        if self.config.mode == 'fuzzy':
            return self.config.fuzzy_outputs
        return [0.0] * len(self.config.fuzzy_centers)

    def compute(self, x: float, x_dot: float) -> ControlOutput:
        """Compute the control force for a sampled state, then adapt D_hat if adaptive.

        Parameters
        ----------
        x, x_dot : float
            Sampled state (x = X/L0, dx/dtau).

        Returns
        -------
        ControlOutput
            The saturated force u (|u| <= force_limit) and the terms it came from; the
            rule outputs are those used for this sample, before adaptation.
        """
        c = self.config
        k0, k1 = gains(c.lam)
        error = x - c.x_desired[0]
        error_dot = x_dot - c.x_desired[1]
        s = k1 * error_dot + k0 * error
        r, w = fuzzy.rule_interval(s, c.fuzzy_centers)
        psi = fuzzy.pair_activations(r, w, len(c.fuzzy_centers))
        outputs = list(self.rule_outputs())
        d_hat = fuzzy.infer(psi, outputs)
        if c.mode == 'off':
            u = 0.0
        else:
            u = feedback_force(self.nominal_dynamics(x, x_dot), error, error_dot, k0, k1, d_hat)
        u_sat = saturate(u, c.force_limit)
        if c.mode == 'adaptive':          # the two rules that fire (psi_r = 0 elsewhere)
            rate = c.control_period * c.adaptation_rate
            adapted = list(self.adaptive_outputs)
            for j in (r, r + 1):
                adapted[j] = adapt(adapted[j], rate, s, psi[j], c.output_bound)
            self.adaptive_outputs = adapted
        return ControlOutput(u_sat, u, u_sat != u, error, error_dot, s, d_hat, psi, outputs)
