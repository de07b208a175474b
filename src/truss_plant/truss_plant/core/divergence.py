"""The one divergence test of the truss: a state that is not finite or beyond the bound.

A state (x, x') of the nondimensional truss has diverged when it is not finite or when
|x| > X_BOUND or |x'| > X_DOT_BOUND. The bound lies far outside anything the model describes
(|x| = 100 stretches the bars to about 100 L0; the paper's truss stays within |x| < 1.5 and
|x'| < 20, the controller's default ``state_bounds``): from such a state the quintic
restoring force (alpha3 eps^5) makes the RK4 step h explode, to overflow and NaN within a
step or two. So a state beyond it is where a run stops meaning anything, and where it stops.

:func:`within_bound` is written once, in comparisons that are False for NaN, for floats and
numpy arrays alike and compiled into the batch engine's kernel: the offline closed loop
(``closed_loop.simulate``), the batch engine and the plant-side node call it, so the three
stop a run at the same step. Nothing here imports rclpy.
"""

from truss_runtime.errors import HardwareError

X_BOUND = 100.0            # |x| = |X/L0| beyond it: diverged
X_DOT_BOUND = 1.0e4        # |dx/dtau| beyond it: diverged
BOUND_TEXT = f'abs(x) <= {X_BOUND:g} and abs(x_dot) <= {X_DOT_BOUND:g}'


def within_bound(x, x_dot):
    """Return whether the state is finite with |x| <= X_BOUND and |x'| <= X_DOT_BOUND.

    Parameters
    ----------
    x, x_dot : float or ndarray
        Displacement x = X/L0 and velocity dx/dtau.

    Returns
    -------
    bool or ndarray of bool
        False where the state has diverged (NaN compares False, so it is caught too).
    """
    return (abs(x) <= X_BOUND) & (abs(x_dot) <= X_DOT_BOUND)


def state_within_bound(state) -> bool:
    """Return whether a state [x, x'] is :func:`within_bound` (the check of ``initial_state``)."""
    return bool(within_bound(state[0], state[1]))


def divergence_text(step: int, tau: float, x: float, x_dot: float) -> str:
    """Return the reason a run stopped: the step, its tau and the state that left the bound."""
    return (f'the truss diverged at step {step}, tau = {tau:.9g}: x = {x:.6g}, '
            f'x_dot = {x_dot:.6g} (a state must be finite with {BOUND_TEXT})')


class TrussDiverged(HardwareError):
    """A plant-side sample that is not :func:`within_bound`: the run cannot go on.

    A plant-side node raises it for the sample it read (the simulated truss's state, or a
    driver's measurement), so that it takes its fault path; the message names the step, its
    tau and the state (:func:`divergence_text`). A HardwareError: the reason says it all.
    """

    def __init__(self, step: int, tau: float, x: float, x_dot: float):
        super().__init__(divergence_text(step, tau, x, x_dot))
        self.step, self.tau, self.x, self.x_dot = step, tau, x, x_dot
