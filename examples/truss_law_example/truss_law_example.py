"""A control-law plugin: a model-free PD law, registered as ``pd_example``."""

from fuzzy_fl_controller.core.laws import ControlLaw, LawStep
from truss_runtime.params import DOUBLE, ParamSpec


class PDExample(ControlLaw):
    """Model-free PD, u = -kp e - kd e' with e = x - x_d; no model, no rules, no state."""

    PARAMS = (ParamSpec('kp', DOUBLE, 0.36, 'Proportional gain kp.', minimum=0.0),
              ParamSpec('kd', DOUBLE, 1.2, 'Derivative gain kd.', minimum=0.0))
    TERMS = ('proportional', 'derivative')
    DESCRIPTION = "model-free PD, u = -kp e - kd e' (example plugin)"

    def step(self, x: float, x_dot: float) -> LawStep:
        """Return u = -kp e - kd e' for the sampled state (the law has no state to advance).

        Parameters
        ----------
        x, x_dot : float
            Sampled state (x = X/L0, dx/dtau).

        Returns
        -------
        LawStep
            The force before saturation, e, e', s = kp e + kd e', and the two terms.
        """
        error = x - self.config.x_desired[0]
        error_dot = x_dot - self.config.x_desired[1]
        proportional = -self.params['kp'] * error
        derivative = -self.params['kd'] * error_dot
        force = proportional + derivative
        return LawStep(force, error, error_dot, -force, terms=(proportional, derivative))
