"""Offline sampled closed loop: the RK4 plant and the controller in the lockstep timing.

The plant steps at plant_rate_factor Omega/pi samples per unit tau, the controller samples
at control_rate_factor Omega/pi (1000 and 200 by default). The timing is the one the ROS
lockstep mode reproduces: the plant publishes the state of every step k = 0 .. N-1; at every
control instant (k a multiple of the decimation plant_rate_factor / control_rate_factor) the
controller computes u from that state and the plant holds it (zero-order hold) over the next
decimation steps. A run ends at the first state that is not within the divergence bound
(:func:`truss_plant.core.divergence.within_bound`; the plant node takes its fault path there):
its trajectory holds the samples before it and says where (``Trajectory.diverged_tau``).
The controller's output goes through the node's rule for a force that is not finite
(:func:`fuzzy_fl_controller.core.safety.checked_output`: the safe command, zero force), so a
law that returns NaN or inf gets here what it gets over ROS; the samples so answered are
counted (``Trajectory.safe_commands``). The node's state check (``state_bounds``) is not
applied here: a state beyond it but within the divergence bound is controlled.
"""

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from fuzzy_fl_controller.core.control_law import error_dynamics, gains, nominal_dynamics
from fuzzy_fl_controller.core.controller import Controller, ControllerConfig
from fuzzy_fl_controller.core.metrics import theorem_metrics
from fuzzy_fl_controller.core.safety import checked_output
from truss_plant.core.divergence import divergence_text, within_bound
from truss_plant.core.integrator import TrussSimulator
from truss_plant.core.model import PlantConfig, decimation, equation_of_motion, excitation
from truss_runtime.params import ParameterError
from truss_runtime.resources import check_memory

TRAJECTORY_BYTES_PER_STEP = 5 * 8      # tau, x, x_dot, force, disturbance_estimate: float64


@dataclass
class Trajectory:
    """Samples at every plant step k = 0 .. N-1, as the plant publishes them.

    ``force[k]`` is the force applied up to the sample, over [tau_k-1, tau_k) (0 at k = 0):
    what a state message reports, since at a control instant the state goes out before the
    command that answers it. ``disturbance_estimate[k]`` is d_hat held over [tau_k, tau_k+1).
    ``diverged_tau``: None, or the tau of the first state that left the divergence bound
    (the run ended there: the samples are those before it, k < diverged_tau / h).
    ``safe_commands``: the control samples answered with the safe command (zero force)
    because the law's force was not finite.
    """

    tau: np.ndarray
    x: np.ndarray
    x_dot: np.ndarray
    force: np.ndarray
    disturbance_estimate: np.ndarray
    diverged_tau: Optional[float] = None
    safe_commands: int = 0


def check_compatible(plant: PlantConfig, controller: Controller) -> int:
    """Check that plant and controller agree on Omega and return the decimation.

    Parameters
    ----------
    plant : PlantConfig
        The plant.
    controller : Controller
        The controller.

    Returns
    -------
    int
        Plant steps per control sample (:func:`truss_plant.core.model.decimation`).

    Raises
    ------
    ParameterError
        If the two Omega differ or the rates are not an integer multiple.
    """
    c = controller.config
    if c.omega != plant.truss.omega:
        raise ParameterError('omega', c.omega, f'the controller\'s differs from the plant\'s '
                             f'omega = {plant.truss.omega:g}: the control period is '
                             'pi/(rate Omega), both nodes must use the same Omega')
    return decimation(plant.plant_rate_factor, c.control_rate_factor)


def simulate(plant: PlantConfig, controller: Controller, periods: float,
             progress: Optional[Callable[[int, int], None]] = None) -> Trajectory:
    """Run the sampled closed loop for ``periods`` forcing periods from the initial state.

    Parameters
    ----------
    plant : PlantConfig
        The plant, its initial state and its step.
    controller : Controller
        The controller; its adaptive state advances with the run.
    periods : float
        Forcing periods 2 pi / Omega to run.
    progress : callable, optional
        Called as ``progress(step, steps)`` every 100 control samples and at the end.

    Returns
    -------
    Trajectory
        The samples of every plant step k = 0 .. N-1; or, if the state at step K left the
        divergence bound, those of k = 0 .. K-1 with ``diverged_tau`` = K h. A control
        sample whose force is not finite applies the safe command, zero force, as the node
        does (counted in ``safe_commands``).

    Raises
    ------
    ValueError
        If plant and controller do not fit together, ``periods`` is not positive, the
        initial state is beyond the divergence bound, or the trajectory cannot fit in
        memory (:class:`truss_runtime.resources.TooLarge`, with the size it would need).
    """
    n_dec = check_compatible(plant, controller)
    n = plant.steps_for_periods(periods)
    check_memory(n * TRAJECTORY_BYTES_PER_STEP,
                 f'the trajectory of {periods:g} periods ({n} plant steps)')
    sim = TrussSimulator(plant)
    if not within_bound(sim.x, sim.x_dot):
        raise ValueError('initial_state: ' + divergence_text(0, 0.0, sim.x, sim.x_dot))
    x = np.empty(n)
    v = np.empty(n)
    u = np.empty(n)
    d_hat = np.empty(n)
    held_d_hat = 0.0
    end, diverged_tau, safe_commands = n, None, 0
    # a diverging truss overflows (inf, NaN) in its last step; within_bound ends the run there
    with np.errstate(over='ignore', invalid='ignore'):
        for k in range(n):
            x[k], v[k], u[k] = sim.x, sim.x_dot, sim.last_step_force
            if k % n_dec == 0:
                out = checked_output(controller, controller.compute(sim.x, sim.x_dot))
                safe_commands += bool(out.fault)
                sim.apply_force(out.force)
                held_d_hat = out.disturbance_estimate
                if progress is not None and k % (100 * n_dec) == 0:
                    progress(k, n)
            d_hat[k] = held_d_hat
            if k + 1 < n:                  # the state after the last sample is never sampled
                sim.step()
                if not within_bound(sim.x, sim.x_dot):
                    end, diverged_tau = k + 1, sim.tau
                    break
    if progress is not None:
        progress(n, n)
    return Trajectory(np.arange(end) * sim.h, x[:end], v[:end], u[:end], d_hat[:end],
                      diverged_tau, safe_commands)


def disturbance(forcing, x, x_dot, p, xi_hat, theta_hat, alpha2_hat, alpha3_hat, b_hat):
    """Return the lumped disturbance d = x'' - f_hat - u, excitation included.

    d = [gamma sin(Omega tau) - xi x' - g(x)] - [-xi_hat x' - g_hat(x)]: the plant's
    equation of motion at u = 0 minus :func:`control_law.nominal_dynamics`.

    Parameters
    ----------
    forcing : float or ndarray
        gamma sin(Omega tau) at the samples.
    x, x_dot : float or ndarray
        State (x = X/L0, dx/dtau).
    p : TrussParams or PlantBatch
        The plant's true parameters.
    xi_hat, theta_hat, alpha2_hat, alpha3_hat, b_hat : float or ndarray
        The controller's estimates.

    Returns
    -------
    float or ndarray
        d, everything the nominal model misses.
    """
    return (equation_of_motion(forcing, x, x_dot, 0.0, p)
            - nominal_dynamics(x, x_dot, xi_hat, theta_hat, alpha2_hat, alpha3_hat, b_hat))


def lumped_disturbance(traj: Trajectory, plant: PlantConfig,
                       controller: Controller) -> np.ndarray:
    """Return d(tau_k) of :func:`disturbance` at every sample of a trajectory."""
    c = controller.config
    return disturbance(excitation(traj.tau, plant.truss), traj.x, traj.x_dot, plant.truss,
                       c.xi, c.theta, c.alpha2_hat, c.alpha3_hat, c.b)


def theorem_numbers(traj: Trajectory, plant: PlantConfig,
                    config: ControllerConfig) -> dict:
    """Measure Theorem 1 on a closed-loop trajectory (:func:`metrics.theorem_metrics`).

    d_hat is the controller's, replayed on the samples at the control instants (a fresh
    controller of ``config``: for an adaptive law the same D_hat as in the run); x~'' is the
    plant's acceleration with the force applied from the sample on, force[k + 1].

    Parameters
    ----------
    traj : Trajectory
        The steps k = 0 .. N - 1 of a run in the timing of :func:`simulate` (a simulation,
        or the log of a simulated plant).
    plant : PlantConfig
        The plant of the run.
    config : ControllerConfig
        The controller of the run.

    Returns
    -------
    dict
        The :data:`metrics.THEOREM_KEYS`, over the last half of the samples; for a run that
        diverged (``traj.diverged_tau``) ``theorem_holds`` is False (its max |x~| is inf).
    """
    n_dec = decimation(plant.plant_rate_factor, config.control_rate_factor)
    n = len(traj.x)
    # gains or states beyond the floats (a diverged run) give inf and NaN, which the
    # metrics skip
    with np.errstate(over='ignore', invalid='ignore'):
        controller = Controller(config)
        d_hat = np.empty(n)
        for k in range(0, n, n_dec):
            d_hat[k:k + n_dec] = controller.compute(float(traj.x[k]),
                                                    float(traj.x_dot[k])).disturbance_estimate
        forcing = excitation(traj.tau, plant.truss)
        error = traj.x - config.x_desired[0]
        error_dot = traj.x_dot - config.x_desired[1]
        u_next = np.append(traj.force[1:], np.nan)
        k0, k1 = gains(config.lam)
        x_ddot = equation_of_motion(forcing, traj.x, traj.x_dot, u_next, plant.truss)
        d = disturbance(forcing, traj.x, traj.x_dot, plant.truss, config.xi, config.theta,
                        config.alpha2_hat, config.alpha3_hat, config.b)
        numbers = theorem_metrics(error, error_dot, d - d_hat,
                                  error_dynamics(x_ddot, error, error_dot, k0, k1), config.lam)
    if traj.diverged_tau is not None:
        numbers['theorem_holds'] = False
    return numbers
