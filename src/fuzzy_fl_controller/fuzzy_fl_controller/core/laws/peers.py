"""Peer laws beside the paper's: sliding mode, adaptive fuzzy sliding mode and PID.

With e = x - x_d, e' = x' - x_d' (x_d constant), f_hat the nominal model of the paper laws
(:func:`control_law.nominal_dynamics`, the estimated alpha, no forcing) and lambda the shared
``lambda``:

* ``smc``: sliding mode with a boundary layer (J.-J. E. Slotine and W. Li, Applied Nonlinear
  Control, Prentice Hall 1991, ch. 7): s = e' + lambda e,
  u = -f_hat - lambda e' - kappa sat(s/phi), sat(v) = max(-1, min(1, v));
* ``fuzzy_smc``: the adaptive fuzzy sliding mode line of work (adaptive fuzzy control after
  L.-X. Wang; a TSK estimate of what the model misses added to a sliding-mode law): as
  ``smc`` minus d_hat(s) = D_hat^T Psi(s), the paper's compensator on the partition
  ``fuzzy_centers`` with D_hat(0) = 0, adapted after each instant as mode ``adaptive`` adapts
  (:func:`paper.adapt_fired`), on this s;
* ``pid``: u = -kp e - kd e' - ki I, no model; I <- clamp(I + e T_c, +-integral_limit) after
  each instant's force. Its reported s is kd e' + kp e (the PD part; the FL laws' s with the
  default gains).

Each law's arithmetic is :mod:`fuzzy_fl_controller.core.control_law`, the functions the
batch kernel compiles. Their own parameters are declared as ``LAW.PARAM`` (``smc.switching_gain``).
"""

from typing import Sequence, Tuple

from fuzzy_fl_controller.core import fuzzy
from fuzzy_fl_controller.core.control_law import (
    integrate_error,
    nominal_dynamics,
    pid_force,
    pid_surface,
    sliding_force,
    sliding_surface,
    switching_term,
)
from fuzzy_fl_controller.core.laws.interface import ControlLaw, LawStep
from fuzzy_fl_controller.core.laws.paper import adapt_fired
from truss_runtime.params import DOUBLE, ParamSpec


def _sliding_params(mode: str) -> Tuple[ParamSpec, ParamSpec]:
    """Return the specs of kappa and phi of the sliding-mode law ``mode``."""
    return (
        ParamSpec('switching_gain', DOUBLE, 0.05, f"Switching gain kappa of mode '{mode}': "
                  'the term kappa sat(s/phi) of its force (nondimensional force).',
                  minimum=0.0, exclusive_minimum=True, symbol='κ'),
        ParamSpec('boundary_layer', DOUBLE, 0.01, f"Boundary layer thickness phi of mode "
                  f"'{mode}': sat(s/phi) is linear for |s| < phi (in units of s = e' + "
                  'lambda e).', minimum=0.0, exclusive_minimum=True, symbol='φ'),
    )


def _errors(config, x: float, x_dot: float) -> Tuple[float, float]:
    """Return (e, e') = (x - x_d, x' - x_d')."""
    return x - config.x_desired[0], x_dot - config.x_desired[1]


class SlidingMode(ControlLaw):
    """Sliding mode with a boundary layer: u = -f_hat - lambda e' - kappa sat(s/phi)."""

    PARAMS = _sliding_params('smc')
    TERMS = ('switching',)
    DESCRIPTION = "sliding mode, u = -f_hat - lambda e' - kappa sat(s/phi), s = e' + lambda e"
    KERNEL = 4
    COMPENSATED = False          # True: minus the adaptive TSK estimate d_hat(s)

    def step(self, x: float, x_dot: float) -> LawStep:
        c = self.config
        error, error_dot = _errors(c, x, x_dot)
        s = sliding_surface(error, error_dot, c.lam)
        r, w = fuzzy.rule_interval(s, c.fuzzy_centers)
        psi = fuzzy.pair_activations(r, w, len(c.fuzzy_centers))
        outputs = list(self.rule_outputs())
        d_hat = fuzzy.infer(psi, outputs) if self.COMPENSATED else 0.0
        switching = switching_term(s, self.params['switching_gain'],
                                   self.params['boundary_layer'])
        f_hat = nominal_dynamics(x, x_dot, c.xi, c.theta, c.alpha2_hat, c.alpha3_hat, c.b)
        u = sliding_force(f_hat, error_dot, c.lam, d_hat, switching)
        if self.COMPENSATED:
            self.outputs = adapt_fired(self.outputs, r, s, psi, c)
        return LawStep(u, error, error_dot, s, d_hat, psi, outputs, (switching,))


class FuzzySlidingMode(SlidingMode):
    """Sliding mode minus the adaptive TSK estimate: D_hat(0) = 0, adapted on s = e' + lambda e."""

    PARAMS = _sliding_params('fuzzy_smc')
    DESCRIPTION = ("sliding mode + adaptive TSK, u = -f_hat - lambda e' - d_hat(s) "
                   '- kappa sat(s/phi)')
    KERNEL = 6
    COMPENSATED = True

    def reset(self) -> None:
        self.outputs = [0.0] * len(self.config.fuzzy_centers)

    def rule_outputs(self) -> Sequence[float]:
        return self.outputs


class Pid(ControlLaw):
    """PID on e without a model: u = -kp e - kd e' - ki I, I clamped to integral_limit."""

    PARAMS = (
        ParamSpec('kp', DOUBLE, 0.36, "Proportional gain kp of mode 'pid'.", minimum=0.0,
                  symbol='k_p'),
        ParamSpec('kd', DOUBLE, 1.2, "Derivative gain kd of mode 'pid' (on e' = x' - x_d').",
                  minimum=0.0, symbol='k_d'),
        ParamSpec('ki', DOUBLE, 0.0, "Integral gain ki of mode 'pid' (on I, the integral of e "
                  'over tau).', minimum=0.0, symbol='k_i'),
        ParamSpec('integral_limit', DOUBLE, 1.0, "Anti-windup of mode 'pid': |I| <= "
                  'integral_limit after each update.', minimum=0.0, exclusive_minimum=True,
                  symbol='I_max'),
    )
    TERMS = ('integral',)
    DESCRIPTION = "PID, u = -kp e - kd e' - ki I (no model), |I| <= integral_limit"
    KERNEL = 5

    def reset(self) -> None:
        self.integral = 0.0

    def step(self, x: float, x_dot: float) -> LawStep:
        c, p = self.config, self.params
        error, error_dot = _errors(c, x, x_dot)
        s = pid_surface(error, error_dot, p['kp'], p['kd'])
        r, w = fuzzy.rule_interval(s, c.fuzzy_centers)
        psi = fuzzy.pair_activations(r, w, len(c.fuzzy_centers))
        integral = self.integral
        u = pid_force(error, error_dot, integral, p['kp'], p['kd'], p['ki'])
        self.integral = integrate_error(integral, error, c.control_period,
                                        p['integral_limit'])
        return LawStep(u, error, error_dot, s, 0.0, psi, list(self.rule_outputs()),
                       (integral,))
