"""A control-law plugin whose force is not finite: NaN and +inf in turn."""

import math

from fuzzy_fl_controller.core.laws import ControlLaw, LawStep


class Law(ControlLaw):
    """u = NaN at the 1st, 3rd, ... control step, +inf at the 2nd, 4th, ... (a broken law)."""

    TERMS = ('calls',)
    DESCRIPTION = 'a broken law: its force is NaN or inf (tests)'

    def reset(self) -> None:
        """Count the steps from zero."""
        self.calls = 0

    def step(self, x: float, x_dot: float) -> LawStep:
        """Return a force that is NaN or +inf, in turn; counts the call.

        Parameters
        ----------
        x, x_dot : float
            Sampled state.

        Returns
        -------
        LawStep
            Force NaN (odd calls) or +inf (even calls), the errors as the paper's laws.
        """
        self.calls += 1
        force = math.inf if self.calls % 2 == 0 else math.nan
        error = x - self.config.x_desired[0]
        error_dot = x_dot - self.config.x_desired[1]
        return LawStep(force, error, error_dot, error_dot + error, terms=(self.calls,))
