"""Offline sampled closed loop: RK4 plant at 1000 Omega/pi, controller at 200 Omega/pi.

The timing is the one the ROS lockstep mode reproduces: the plant publishes the state of
every step k = 0 .. N-1; at every control instant (k a multiple of the decimation
plant_rate_factor / control_rate_factor) the controller computes u from that state and the
plant holds it (zero-order hold) over the next decimation steps.
"""

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from fuzzy_fl_controller.control_law import FuzzyFeedbackLinearization
from truss_plant.integrator import TrussSimulator
from truss_plant.model import PlantConfig, decimation, restoring_force


@dataclass
class Trajectory:
    """Samples at every plant step k = 0 .. N-1, as the plant publishes them.

    ``force[k]`` is the force applied up to the sample, over [tau_k-1, tau_k) (0 at k = 0):
    what a state message reports, since at a control instant the state goes out before the
    command that answers it. ``disturbance_estimate[k]`` is d_hat held over [tau_k, tau_k+1).
    """

    tau: np.ndarray
    x: np.ndarray
    x_dot: np.ndarray
    force: np.ndarray
    disturbance_estimate: np.ndarray


def check_compatible(plant: PlantConfig, controller: FuzzyFeedbackLinearization) -> int:
    """Check that plant and controller agree on Omega; return the decimation."""
    c = controller.config
    if c.omega != plant.truss.omega:
        raise ValueError(f'controller omega = {c.omega:g} differs from plant omega = '
                         f'{plant.truss.omega:g}: the control period is pi/(rate Omega), '
                         'both nodes must use the same Omega')
    return decimation(plant.plant_rate_factor, c.control_rate_factor)


def simulate(plant: PlantConfig, controller: FuzzyFeedbackLinearization, periods: float,
             progress: Optional[Callable[[int, int], None]] = None) -> Trajectory:
    """Run the sampled closed loop for ``periods`` forcing periods from the initial state."""
    n_dec = check_compatible(plant, controller)
    n = plant.steps_for_periods(periods)
    sim = TrussSimulator(plant)
    x = np.empty(n)
    v = np.empty(n)
    u = np.empty(n)
    d_hat = np.empty(n)
    held_d_hat = 0.0
    for k in range(n):
        x[k], v[k], u[k] = sim.x, sim.x_dot, sim.last_step_force
        if k % n_dec == 0:
            out = controller.compute(sim.x, sim.x_dot)
            sim.apply_force(out.force)
            held_d_hat = out.disturbance_estimate
            if progress is not None and k % (100 * n_dec) == 0:
                progress(k, n)
        d_hat[k] = held_d_hat
        sim.step()
    if progress is not None:
        progress(n, n)
    return Trajectory(np.arange(n) * sim.h, x, v, u, d_hat)


def lumped_disturbance(traj: Trajectory, plant: PlantConfig,
                       controller: FuzzyFeedbackLinearization) -> np.ndarray:
    """d = x'' - f_hat - u: everything the nominal model misses, excitation included.

    d(tau) = gamma sin(Omega tau) - xi x' - g(x) + xi_hat x' + g_hat(x), at every sample.
    """
    p, c = plant.truss, controller.config
    g = restoring_force(traj.x, p.theta, p.alpha2, p.alpha3, p.b)
    g_hat = restoring_force(traj.x, c.theta, c.alpha2_hat, c.alpha3_hat, c.b)
    return (p.gamma * np.sin(p.omega * traj.tau) - p.xi * traj.x_dot - g
            + c.xi * traj.x_dot + g_hat)
