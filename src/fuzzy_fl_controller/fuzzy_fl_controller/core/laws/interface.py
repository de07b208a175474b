"""The control-law interface: what a law is to the controller, the node and the batch engine.

A law is a class derived from :class:`ControlLaw`. It declares its own parameters as
``ParamSpec`` s (``PARAMS``; the node declares them under the law's name, ``smc.switching_gain``),
the names of the terms it reports (``TERMS``, into ``ControllerStatus.terms``), and computes,
at each control instant, the force before saturation from the sampled state (:meth:`step`).
It may hold state (an integral, adapted weights) that :meth:`reset` clears; a law is built
reset. :class:`fuzzy_fl_controller.core.controller.Controller` wraps the one law in use: it
saturates the force at ``force_limit``, and builds a fresh law on a mode switch.

The batch engine runs a built-in law in its compiled kernel (``KERNEL``: the law's branch
there); any other law runs there scenario by scenario through :meth:`step`
(:func:`fuzzy_fl_controller.core.batch.simulate_batch`). Nothing here imports rclpy.
"""

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Mapping, Optional, Sequence, Tuple

from truss_runtime.params import ParamSpec

if TYPE_CHECKING:                               # the configuration imports the registry
    from fuzzy_fl_controller.core.controller import ControllerConfig


@dataclass(frozen=True)
class LawStep:
    """What one control step of a law computed (the content of a ControllerStatus).

    ``force`` is the force before saturation; ``s`` the law's combined error (its sliding
    variable); ``activations`` and ``rule_outputs`` the fuzzy rules' psi_r and D_hat_r, one
    per centre (zeros for a law without rules); ``terms`` one value per name of the law's
    ``TERMS``.
    """

    force: float
    error: float
    error_dot: float
    s: float
    disturbance_estimate: float = 0.0
    activations: Sequence[float] = ()
    rule_outputs: Sequence[float] = ()
    terms: Tuple[float, ...] = ()


class ControlLaw:
    """Base class of a control law: subclass it, set the class attributes, write :meth:`step`.

    Class attributes
    ----------------
    PARAMS : sequence of ParamSpec
        The law's own parameters, named without the law's prefix (``switching_gain``); their
        values reach the law validated, as ``self.params`` (a dict by these names).
    TERMS : sequence of str
        Names of the values of ``LawStep.terms`` (published as ``ControllerStatus.terms``,
        named in ``term_names``).
    DESCRIPTION : str
        One line: what the law is (the ``mode`` parameter's description lists them).
    KERNEL : int or None
        Built-in laws only: the law's branch in the compiled batch kernel; None runs the law
        scenario by scenario in the batch engine.

    Parameters
    ----------
    config : ControllerConfig
        The controller's parameters (estimates, set point, lambda, control period, the
        fuzzy partition, force limit); read at each step, so that run-time changes apply.
    params : mapping
        The law's own parameter values (validated against ``PARAMS``).
    """

    PARAMS: ClassVar[Sequence[ParamSpec]] = ()
    TERMS: ClassVar[Sequence[str]] = ()
    DESCRIPTION: ClassVar[str] = ''
    KERNEL: ClassVar[Optional[int]] = None

    def __init__(self, config: 'ControllerConfig', params: Mapping[str, Any]):
        self.config = config
        self.params = dict(params)
        self.reset()

    def reset(self) -> None:
        """Clear the law's state (an integral, adapted weights): as built."""

    def configure(self, config: 'ControllerConfig', params: Mapping[str, Any]) -> None:
        """Take changed parameters at run time; the law's state is kept."""
        self.config = config
        self.params = dict(params)

    def step(self, x: float, x_dot: float) -> LawStep:
        """Compute one control instant from the sampled state, then advance the law's state.

        Parameters
        ----------
        x, x_dot : float
            Sampled state (x = X/L0, dx/dtau).

        Returns
        -------
        LawStep
            The force before saturation and the status terms; the state (say an integral)
            advances after the force is computed, once per call.
        """
        raise NotImplementedError

    def rule_outputs(self) -> Sequence[float]:
        """Return the rule outputs D_hat_r the law uses now, one per centre (zeros if none)."""
        return [0.0] * len(self.config.fuzzy_centers)
