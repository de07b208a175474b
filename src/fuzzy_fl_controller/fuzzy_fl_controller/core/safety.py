"""The controller's safety layer: state checks and the safe command (no rclpy).

What the controller node calls instead of the bare control law. A sampled state is
rejected if it is non-finite or outside ``state_bounds``; the answer is then the safe
command, zero force, with the reason in ``ControlOutput.fault`` (published in the status).
The law's force is saturated at ``force_limit`` by the controller; a law whose force is
not finite (NaN or infinite before saturation: a plugin's bug, or a built-in law with
extreme parameter values) is answered with the safe command too, fault
``force_non_finite`` (:func:`checked_output`; the offline loop, ``recheck`` and the batch
kernel apply the same rule). The law's state (the adaptive rule outputs, an integral) is not
touched by a rejected state; after a non-finite force it has advanced as after any step.
"""

import math
from typing import Optional, Sequence

from fuzzy_fl_controller.core.controller import Controller, ControlOutput
from truss_runtime.params import DOUBLE, DOUBLE_ARRAY, ParamSpec

SAFE_FORCE = 0.0

FAULTS = ('state_non_finite', 'state_out_of_bounds', 'state_stale', 'force_non_finite')


def _ordered_bounds(values: Sequence[float]) -> bool:
    return (len(values) == 4 and all(math.isfinite(v) for v in values)
            and values[0] < values[1] and values[2] < values[3])


SAFETY_PARAMS = [
    ParamSpec('state_bounds', DOUBLE_ARRAY, [-1.5, 1.5, -20.0, 20.0], '[x_min, x_max, '
              'x_dot_min, x_dot_max]: a state outside these (or non-finite) is rejected and '
              'answered with the safe command (zero force).', length=4,
              check=_ordered_bounds, check_text='finite, x_min < x_max, x_dot_min < x_dot_max'),
    ParamSpec('state_timeout', DOUBLE, 0.25, 'Realtime: wall seconds without a valid state '
              'after which the controller publishes the safe command (zero force) every '
              'control period, until fresh states return.', minimum=0.0,
              exclusive_minimum=True),
]


def state_fault(x: float, x_dot: float, bounds: Sequence[float]) -> Optional[str]:
    """Return why the state (x, x') must be rejected, or None if it is acceptable.

    Parameters
    ----------
    x, x_dot : float
        Sampled state (x = X/L0, dx/dtau).
    bounds : sequence of float
        [x_min, x_max, x_dot_min, x_dot_max], inclusive.

    Returns
    -------
    str or None
        'state_non_finite', 'state_out_of_bounds', or None for a finite state within bounds.
    """
    if not (math.isfinite(x) and math.isfinite(x_dot)):
        return 'state_non_finite'
    if not (bounds[0] <= x <= bounds[1] and bounds[2] <= x_dot <= bounds[3]):
        return 'state_out_of_bounds'
    return None


def safe_output(law: Controller, fault: str) -> ControlOutput:
    """Return the safe command (zero force) with ``fault`` as the reason; no error terms.

    Parameters
    ----------
    law : Controller
        The law whose rule outputs D_hat the output reports.
    fault : str
        The reason, one of :data:`FAULTS`.

    Returns
    -------
    ControlOutput
        Force 0, not saturated, zero activations and law terms.
    """
    n = len(law.config.fuzzy_centers)
    return ControlOutput(SAFE_FORCE, SAFE_FORCE, False, 0.0, 0.0, 0.0, 0.0, [0.0] * n,
                         list(law.rule_outputs()), fault, law.term_names,
                         (0.0,) * len(law.term_names))


def checked_output(law: Controller, out: ControlOutput) -> ControlOutput:
    """Return ``out``, or the safe command if the law's force is not finite.

    Parameters
    ----------
    law : Controller
        The controller that computed ``out``.
    out : ControlOutput
        Its output for one sample.

    Returns
    -------
    ControlOutput
        ``out`` when its force before saturation is finite; else the safe command (zero
        force) with fault ``force_non_finite``. Its force is finite either way.
    """
    if math.isfinite(out.force_unsaturated) and math.isfinite(out.force):
        return out
    return safe_output(law, 'force_non_finite')


class SafeController:
    """The control law behind the state checks: every output has a finite force."""

    def __init__(self, law: Controller, state_bounds: Sequence[float]):
        self.law = law
        self.state_bounds = tuple(state_bounds)

    def state_fault(self, x: float, x_dot: float) -> Optional[str]:
        """Return why the state must be rejected under ``state_bounds``, or None."""
        return state_fault(x, x_dot, self.state_bounds)

    def compute(self, x: float, x_dot: float) -> ControlOutput:
        """Return the law's output for an accepted state, else the safe command.

        Parameters
        ----------
        x, x_dot : float
            Sampled state (x = X/L0, dx/dtau).

        Returns
        -------
        ControlOutput
            With a finite force: for a rejected state (the law not called) or a force not
            finite before saturation (:func:`checked_output`), the safe command with the
            reason in ``fault``.
        """
        fault = self.state_fault(x, x_dot)
        if fault is not None:
            return safe_output(self.law, fault)
        return checked_output(self.law, self.law.compute(x, x_dot))

    def safe(self, fault: str) -> ControlOutput:
        """Return the safe command for a fault found outside the state check (a stale state)."""
        return safe_output(self.law, fault)
