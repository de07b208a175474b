"""The paper's laws: off, feedback linearization, fuzzy FL and adaptive fuzzy FL.

With e = x - x_d, s = k1 e' + k0 e and (k0, k1) = (lambda^2, 2 lambda) (eq. binom, n = 2):

* ``off``:      u = 0 (the errors and the rule activations are still reported);
* ``fl``:       u = -f_hat + x_d'' - k0 e - k1 e' (eq. lawfl);
* ``fuzzy``:    u = -f_hat + x_d'' - k0 e - k1 e' - d_hat(s), d_hat = D_hat^T Psi(s) with the
  configured rule outputs ``fuzzy_outputs`` (eq. lawfuzzy);
* ``adaptive`` (beyond the paper): as ``fuzzy`` with D_hat(0) = 0 and, after each control
  instant, D_hat_r <- proj(D_hat_r + T_c vartheta s psi_r) onto |D_hat_r| <= D_max.

Their parameters are the paper's, top-level ones of the controller (``lambda``,
``fuzzy_outputs``, ``adaptation_rate``, ``output_bound``); their arithmetic is
:mod:`fuzzy_fl_controller.core.control_law`, the same functions the batch kernel compiles.
"""

from typing import List, Sequence

from fuzzy_fl_controller.core import fuzzy
from fuzzy_fl_controller.core.control_law import (
    adapt,
    combined_error,
    feedback_force,
    gains,
    nominal_dynamics,
)
from fuzzy_fl_controller.core.laws.interface import ControlLaw, LawStep


class PaperLaw(ControlLaw):
    """Feedback linearization with the TSK compensator d_hat(s) of :meth:`rule_outputs`."""

    FEEDBACK = True              # False: u = 0 (off)

    def f_hat(self, x: float, x_dot: float) -> float:
        """Return f_hat(x, x') with the controller's estimates (:func:`nominal_dynamics`)."""
        c = self.config
        return nominal_dynamics(x, x_dot, c.xi, c.theta, c.alpha2_hat, c.alpha3_hat, c.b)

    def step(self, x: float, x_dot: float) -> LawStep:
        c = self.config
        k0, k1 = gains(c.lam)
        error = x - c.x_desired[0]
        error_dot = x_dot - c.x_desired[1]
        s = combined_error(error, error_dot, k0, k1)
        r, w = fuzzy.rule_interval(s, c.fuzzy_centers)
        psi = fuzzy.pair_activations(r, w, len(c.fuzzy_centers))
        outputs = list(self.rule_outputs())
        d_hat = fuzzy.infer(psi, outputs)
        u = feedback_force(self.f_hat(x, x_dot), error, error_dot, k0, k1, d_hat) \
            if self.FEEDBACK else 0.0
        self.advance(r, w, s, psi)
        return LawStep(u, error, error_dot, s, d_hat, psi, outputs)

    def advance(self, r: int, w: float, s: float, psi: List[float]) -> None:
        """Advance the law's state after the force of a control instant (none here)."""


class Off(PaperLaw):
    """u = 0."""

    DESCRIPTION = "u = 0 (errors and rule activations still reported)"
    FEEDBACK = False
    KERNEL = 0


class FeedbackLinearization(PaperLaw):
    """Conventional FL, eq. lawfl."""

    DESCRIPTION = 'feedback linearization, u = -f_hat - k0 e - k1 e\''
    KERNEL = 1


class FuzzyFL(PaperLaw):
    """FL with the TSK compensator of the configured rule outputs, eq. lawfuzzy."""

    DESCRIPTION = 'FL + TSK compensation with the rule outputs fuzzy_outputs'
    KERNEL = 2

    def rule_outputs(self) -> Sequence[float]:
        return self.config.fuzzy_outputs


class AdaptiveFuzzyFL(PaperLaw):
    """FL with the adaptive TSK compensator: D_hat(0) = 0, adapted with projection."""

    DESCRIPTION = 'FL + adaptive TSK (D_hat(0) = 0, adaptation_rate, output_bound)'
    KERNEL = 3

    def reset(self) -> None:
        self.outputs = [0.0] * len(self.config.fuzzy_centers)

    def rule_outputs(self) -> Sequence[float]:
        return self.outputs

    def advance(self, r: int, w: float, s: float, psi: List[float]) -> None:
        """Adapt the two rules that fired (psi_r = 0 elsewhere) over one control period."""
        self.outputs = adapt_fired(self.outputs, r, s, psi, self.config)


def adapt_fired(outputs: Sequence[float], r: int, s: float, psi: Sequence[float],
                config) -> List[float]:
    """Return the rule outputs after one adaptation step of the two rules that fired.

    D_hat_j <- proj(D_hat_j + T_c vartheta s psi_j) onto |D_hat_j| <= D_max for j = r, r + 1
    (:func:`control_law.adapt`; psi_j = 0 elsewhere, so the others stay): the update of
    modes ``adaptive`` and ``fuzzy_smc``, each on its own s.

    Parameters
    ----------
    outputs : sequence of float
        D_hat before the step, one per centre.
    r : int
        Left rule of the pair that fired (:func:`fuzzy.rule_interval`).
    s : float
        The law's combined error (sliding variable) at this control instant.
    psi : sequence of float
        The normalised activations Psi(s).
    config : ControllerConfig
        Gives T_c (``control_period``), vartheta (``adaptation_rate``) and D_max
        (``output_bound``).

    Returns
    -------
    list of float
        The new D_hat (a new list; ``outputs`` is not changed).
    """
    rate = config.control_period * config.adaptation_rate
    adapted = list(outputs)
    for j in (r, r + 1):
        adapted[j] = adapt(adapted[j], rate, s, psi[j], config.output_bound)
    return adapted
