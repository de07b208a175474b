"""Fixed-step fourth-order Runge-Kutta integration of the truss (the paper's RK4 scheme)."""

from truss_plant.core.model import PlantConfig, equation_of_motion, excitation


def rk4_step(tau: float, x, x_dot, u, h: float, p):
    """Advance the truss by one classical RK4 step of size h.

    The system is x' = y, y' = gamma sin(Omega tau) - xi y - g(x) + u. The excitation is
    evaluated at each stage time (tau, tau + h/2, tau + h); the control force ``u`` is held
    constant over the step (zero-order hold).

    Parameters
    ----------
    tau : float
        Nondimensional time of the state (shared by a batch).
    x, x_dot, u : float or ndarray
        State (x = X/L0, dx/dtau) and control force: floats or arrays of shape (M,).
    h : float
        Step size in units of tau (shared by a batch).
    p : TrussParams or PlantBatch
        Truss parameters (floats, or arrays of shape (M,)).

    Returns
    -------
    tuple
        (x, dx/dtau) at tau + h.
    """
    return rk4_step_forced(x, x_dot, u, h, p, excitation(tau, p),
                           excitation(tau + 0.5 * h, p), excitation(tau + h, p))


def rk4_step_forced(x, x_dot, u, h: float, p, forcing_start, forcing_mid, forcing_end):
    """Advance the truss by the RK4 step of :func:`rk4_step`, the excitation given.

    k1 = f(tau, y), k2 = f(tau + h/2, y + h/2 k1), k3 = f(tau + h/2, y + h/2 k2),
    k4 = f(tau + h, y + h k3), y <- y + h/6 (k1 + 2 k2 + 2 k3 + k4), y = (x, x'), with
    f = (x', :func:`truss_plant.core.model.equation_of_motion`). The single RK4 of the project:
    the plant, the batch engine (compiled, with a table of sin(Omega tau) shared by its
    scenarios) and the chaos indicators step with it.

    Parameters
    ----------
    x, x_dot, u : float or ndarray
        State (x = X/L0, dx/dtau) and control force, as for :func:`rk4_step`.
    h : float
        Step size in units of tau.
    p : TrussParams or PlantBatch
        Truss parameters.
    forcing_start, forcing_mid, forcing_end : float or ndarray
        gamma sin(Omega tau) at tau, tau + h/2 and tau + h.

    Returns
    -------
    tuple
        (x, dx/dtau) at tau + h.
    """
    hh = 0.5 * h
    k1x = x_dot
    k1v = equation_of_motion(forcing_start, x, x_dot, u, p)
    x2, v2 = x + hh * k1x, x_dot + hh * k1v
    k2x = v2
    k2v = equation_of_motion(forcing_mid, x2, v2, u, p)
    x3, v3 = x + hh * k2x, x_dot + hh * k2v
    k3x = v3
    k3v = equation_of_motion(forcing_mid, x3, v3, u, p)
    x4, v4 = x + h * k3x, x_dot + h * k3v
    k4x = v4
    k4v = equation_of_motion(forcing_end, x4, v4, u, p)
    return (x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x),
            x_dot + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v))


class TrussSimulator:
    """The simulated plant: state, step index and the held control force.

    ``force`` is the force that the next step will apply; ``last_step_force`` the one the
    step that led to the current state applied (what a state sample reports).

    ``tau`` is always ``step * h`` (no accumulated rounding), so runs are reproducible
    bit for bit whoever drives the stepping.
    """

    def __init__(self, config: PlantConfig):
        self.config = config
        self.h = config.step_size
        self.step_index = 0
        self.x, self.x_dot = config.initial_state
        self.force = 0.0
        self.last_step_force = 0.0

    @property
    def tau(self) -> float:
        """Nondimensional time of the current state."""
        return self.step_index * self.h

    def apply_force(self, force: float) -> None:
        """Hold ``force`` (nondimensional u, zero-order hold) from the next step on."""
        self.force = float(force)

    def step(self) -> None:
        """Advance one RK4 step of size h with the held force (kept as last_step_force)."""
        self.last_step_force = self.force
        self.x, self.x_dot = rk4_step(self.tau, self.x, self.x_dot, self.force, self.h,
                                      self.config.truss)
        self.step_index += 1
