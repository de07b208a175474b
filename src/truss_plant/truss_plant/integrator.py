"""Fixed-step fourth-order Runge-Kutta integration of the truss (the paper's RK4 scheme)."""

import math
from typing import Tuple

from truss_plant.model import PlantConfig, TrussParams, restoring_force


def rk4_step(tau: float, x: float, x_dot: float, u: float, h: float,
             p: TrussParams) -> Tuple[float, float]:
    """One classical RK4 step of x' = y, y' = gamma sin(Omega tau) - xi y - g(x) + u.

    The excitation gamma sin(Omega tau) is evaluated at each stage time (tau, tau + h/2,
    tau + h); the control force ``u`` is held constant over the step (zero-order hold).
    """
    gam, om, xi = p.gamma, p.omega, p.xi
    th, a2, a3, b = p.theta, p.alpha2, p.alpha3, p.b
    hh = 0.5 * h
    forcing_mid = gam * math.sin(om * (tau + hh))

    k1x = x_dot
    k1v = gam * math.sin(om * tau) - xi * x_dot - restoring_force(x, th, a2, a3, b) + u
    x2, v2 = x + hh * k1x, x_dot + hh * k1v
    k2x = v2
    k2v = forcing_mid - xi * v2 - restoring_force(x2, th, a2, a3, b) + u
    x3, v3 = x + hh * k2x, x_dot + hh * k2v
    k3x = v3
    k3v = forcing_mid - xi * v3 - restoring_force(x3, th, a2, a3, b) + u
    x4, v4 = x + h * k3x, x_dot + h * k3v
    k4x = v4
    k4v = gam * math.sin(om * (tau + h)) - xi * v4 - restoring_force(x4, th, a2, a3, b) + u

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
        """Set the force held (zero-order hold) from the next step on."""
        self.force = float(force)

    def step(self) -> None:
        """Advance one RK4 step of size h with the held force (kept as last_step_force)."""
        self.last_step_force = self.force
        self.x, self.x_dot = rk4_step(self.tau, self.x, self.x_dot, self.force, self.h,
                                      self.config.truss)
        self.step_index += 1
