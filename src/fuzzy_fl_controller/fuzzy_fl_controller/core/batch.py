"""Vectorized closed loop over M scenarios at once, with metrics computed on the fly.

:func:`simulate_batch` runs M plants (:class:`truss_plant.core.batch.PlantBatch`) under M
controllers (:class:`~fuzzy_fl_controller.core.controller_batch.ControllerBatch`, both
importable from here) in a numba kernel and returns a
:class:`~fuzzy_fl_controller.core.controller_batch.BatchResult`.

The arithmetic is not repeated here: the plant steps with
:func:`truss_plant.core.integrator.rk4_step` on arrays of shape (M,), and the controller
calls the functions of :mod:`control_law` (gains, nominal_dynamics, feedback_force, saturate,
adapt, and the peer laws' sliding_surface, switching_term, sliding_force, pid_force,
integrate_error) and :func:`fuzzy.rule_pair`, the same functions the scalar core calls
with floats:

* sampling: u is computed at every ``decimation``-th plant step from the sampled state and held
  (zero-order hold) over the next ``decimation`` steps (:func:`closed_loop.simulate`);
* controller (:meth:`controller.Controller.compute`), each law's step in
  :mod:`batch_laws`: in mode 'off' u = 0; in 'fl' d_hat = 0; in 'fuzzy' the configured
  D_hat; in 'adaptive' and 'fuzzy_smc' D_hat(0) = 0, adapted after each sample; 'smc' and
  'pid' without rules (D_hat = 0), 'pid' with its integral per scenario;
* metrics (:func:`metrics.compute_metrics`), streamed: over the samples k >= N // 2,
  max_abs_error, rms_error, mean_error (e = x - x_d), rms_force, max_abs_force, with
  force[k] the force applied up to sample k (``TrussSimulator.last_step_force``); over the
  whole run snap_through_count; and x_final = x[N - 1]. No trajectory is stored;
* divergence (:mod:`truss_plant.core.divergence`, the test of the scalar core and the plant
  node): a scenario whose state leaves the bound at sample K ends there, its metrics those
  of the samples k < K (``diverged``, ``diverged_tau`` = K h, ``max_abs_error`` inf).

The kernel is :mod:`fuzzy_fl_controller.core.batch_kernel`.

Every scenario may have its own physical parameters, initial state, controller parameters and
mode (``mode`` is an array: modes mix freely in one batch). Shared by the whole batch, because
they fix the time grid or the partition: Omega, plant_rate_factor, control_rate_factor and the
fuzzy centres C.

Scalars and arrays agree to the last bit in the plant and the controller (IEEE +, -, *, /,
sqrt are correctly rounded in numpy as in Python, sin(Omega tau) is one ``math.sin`` per stage
shared by all scenarios); what differs is the summation order of rms_error, mean_error and
rms_force (streamed here, pairwise in ``np.mean``).

The uncontrolled truss over M parameter sets (bifurcation diagram, largest Lyapunov exponent)
is :mod:`truss_plant.core.chaos` (poincare_batch, largest_lyapunov_batch).

Nothing here imports rclpy.
"""

from typing import Callable, Dict, Optional

import numpy as np

from fuzzy_fl_controller.core.batch_kernel import (
    EXCITATION_BYTES_PER_STEP,
    compiled_kernel,
    excitation_table,
)
from fuzzy_fl_controller.core.closed_loop import simulate, theorem_numbers
from fuzzy_fl_controller.core.controller import Controller, ControllerConfig
from fuzzy_fl_controller.core.controller_batch import BatchResult, ControllerBatch
from fuzzy_fl_controller.core.laws import registry
from fuzzy_fl_controller.core.laws.paper import FuzzyFL
from fuzzy_fl_controller.core.metrics import (
    DIVERGENCE_KEYS,
    METRIC_KEYS,
    compute_metrics,
    theorem_bounds,
)
from truss_plant.core.batch import PlantBatch
from truss_plant.core.model import decimation
from truss_runtime.resources import check_memory

__all__ = ['BatchResult', 'ControllerBatch', 'PlantBatch', 'Progress', 'excitation_table',
           'load_kernel', 'scalar_reference', 'simulate_batch']

Progress = Callable[[int, int], None]


def load_kernel() -> None:
    """Compile the kernel, or load it from the cache, now (a worker's start-up).

    Runs one scenario of the default configuration for a hundredth of a period.
    """
    from truss_plant.core.model import PlantConfig
    simulate_batch(PlantBatch.from_config(PlantConfig.from_dict({}), size=1),
                   ControllerBatch.from_config(ControllerConfig.from_dict({}), size=1), 0.01)


def simulate_batch(plant: PlantBatch, controller: ControllerBatch, periods: float,
                   progress: Optional[Progress] = None,
                   chunk: int = 1024, theorem: bool = False) -> BatchResult:
    """Run the closed loop of M scenarios for ``periods`` forcing periods; metrics streamed.

    Same timing as :func:`closed_loop.simulate`: samples k = 0 .. N - 1 (N =
    round(2 periods plant_rate_factor)), the controller at every k multiple of the decimation,
    its force held over the next decimation steps; force[k] is the force applied up to sample
    k. Runs the compiled kernel (:func:`batch_kernel.compiled_kernel`; the first call in a
    process compiles it or loads it from the cache) over ``chunk`` scenarios at a time.

    A scenario whose state leaves the divergence bound at sample K (the test of
    :mod:`truss_plant.core.divergence`, as :func:`closed_loop.simulate` does) ends there:
    it is run again for K samples, so that its metrics, final state and rule outputs are
    those of the samples k < K, bit for bit the scalar core's truncated run; then
    ``diverged`` is True, ``diverged_tau`` = K h and ``max_abs_error`` inf (and
    ``theorem_holds`` False).

    Parameters
    ----------
    plant : PlantBatch
        The M plants.
    controller : ControllerBatch
        The M controllers; same Omega as the plants.
    periods : float
        Forcing periods 2 pi / Omega to run.
    progress : callable, optional
        Called as ``progress(done, M)`` after each chunk.
    chunk : int
        Scenarios per kernel call.
    theorem : bool
        Also stream the :data:`metrics.THEOREM_KEYS` (Theorem 1 measured on each run).

    Returns
    -------
    BatchResult
        Metrics (:data:`metrics.METRIC_KEYS`, :data:`metrics.DIVERGENCE_KEYS`: diverged_tau
        NaN where a run did not diverge), final states and rule outputs of every scenario.

    Raises
    ------
    ValueError
        If the batches are empty or differ in size or Omega, the rates are not an integer
        multiple, or the excitation table cannot fit in memory (TooLarge).
    """
    if len(plant) != len(controller):
        raise ValueError(f'{len(plant)} plants but {len(controller)} controllers')
    if controller.omega != plant.omega:
        raise ValueError(f'controller omega = {controller.omega:g} differs from plant omega = '
                         f'{plant.omega:g}')
    n_dec = decimation(plant.plant_rate_factor, controller.control_rate_factor)
    m = len(plant)
    if m == 0:
        raise ValueError('simulate_batch needs at least one scenario')
    n = plant.config(0).steps_for_periods(periods)
    h = plant.step_size
    check_memory(n * EXCITATION_BYTES_PER_STEP,
                 f'the excitation table of {periods:g} periods ({n} plant steps)')
    codes = kernel_codes(controller)
    initial = np.zeros((m, len(controller.fuzzy_centers)))
    fuzzy_mode = codes == FuzzyFL.KERNEL
    initial[fuzzy_mode] = controller.fuzzy_outputs[fuzzy_mode]
    outputs = initial.copy()
    pl = _columns(plant.theta, plant.gamma, plant.xi, plant.b, plant.alpha2, plant.alpha3,
                  plant.initial_state[:, 0], plant.initial_state[:, 1])
    ct = kernel_controls(controller, codes)
    centers = np.array(controller.fuzzy_centers, dtype=float)
    # kernel outputs: sum_e -> mean_error, sum_e2 -> rms_error, sum_u2 -> rms_force, max_u,
    # e_max -> max_abs_error, e_min (work), snaps, x_final, and the three of the theorem
    out = tuple(np.zeros(m) for _ in range(11))
    final = np.empty((m, 2))
    diverged_at = np.full(m, n, dtype=np.int64)
    compiled = np.flatnonzero(codes >= 0)
    compiled = compiled[np.argsort(codes[compiled], kind='stable')]   # runs of one law
    if len(compiled):
        kernel = compiled_kernel()
        sines = excitation_table(plant.omega, h, n)

    def run(rows, steps: int) -> None:
        """Run the scenarios ``rows`` for ``steps`` samples; their results into the arrays."""
        results = (outputs[rows].copy(), tuple(o[rows].copy() for o in out),
                   final[rows].copy(), diverged_at[rows].copy())
        kernel(tuple(col[rows].copy() for col in pl),          # x, v are stepped in place
               _take(ct, rows), results[0], centers,
               tuple(t[:steps] for t in sines), h, steps, n_dec, theorem, *results[1:])
        outputs[rows], final[rows], diverged_at[rows] = results[0], results[2], results[3]
        for o, r in zip(out, results[1]):
            o[rows] = r

    for a in range(0, len(compiled), chunk):
        rows = compiled[a:a + chunk]
        run(rows, n)
        if progress is not None:
            progress(a + len(rows), m)
    diverged = diverged_at < n
    for end in np.unique(diverged_at[diverged]):   # stepped on in NaN: again, to the last
        rows = np.flatnonzero(diverged_at == end)   # sample before (the part before)
        outputs[rows] = initial[rows]
        run(rows, int(end))
        diverged_at[rows] = end
    sum_e, sum_e2, sum_u2, max_u, e_max, _, snaps, x_final, eps, e_dot_max, resid = out
    e_max[diverged] = np.inf
    metrics = {'max_abs_error': e_max, 'rms_error': sum_e2, 'mean_error': sum_e,
               'rms_force': sum_u2, 'max_abs_force': max_u,
               'snap_through_count': snaps.astype(np.int64), 'x_final': x_final,
               'diverged': diverged, 'diverged_tau': np.where(diverged, diverged_at * h, np.nan)}
    assert tuple(metrics) == METRIC_KEYS + DIVERGENCE_KEYS
    if theorem:
        bound_x, bound_x_dot = theorem_bounds(eps, controller.lam)
        metrics.update(epsilon=eps, bound_x=bound_x, bound_x_dot=bound_x_dot,
                       max_abs_error_dot=e_dot_max, sampled_loop_residual=resid,
                       theorem_holds=(e_max <= bound_x) & (e_dot_max <= bound_x_dot))
    for done, i in enumerate(np.flatnonzero(codes < 0), start=len(compiled) + 1):
        _run_scalar(plant, controller, int(i), periods, theorem, metrics, final, outputs)
        if progress is not None and (done % chunk == 0 or done == m):
            progress(done, m)
    return BatchResult(metrics, final, outputs)


def _columns(*arrays) -> tuple:
    """Return the arrays as a tuple of contiguous float64 arrays (the kernel's columns)."""
    return tuple(np.ascontiguousarray(a, dtype=float) for a in arrays)


def _take(columns, rows):
    """Return the nested tuple of columns ``columns`` at the scenarios ``rows``."""
    return tuple(_take(c, rows) if isinstance(c, tuple) else c[rows] for c in columns)


def kernel_controls(controller: ControllerBatch, codes: np.ndarray) -> tuple:
    """Return the controllers' columns as the kernel reads them (its argument ``ct``).

    (codes, shared, smc, pid, fuzzy_smc), each (M,) arrays: shared = (lambda, x_d, x_d',
    xi_hat, theta_hat, alpha2_hat, alpha3_hat, b_hat, T_c vartheta, D_max, u_max, T_c);
    smc and fuzzy_smc = (kappa, phi); pid = (kp, kd, ki, integral_limit), from
    ``controller.law_column``.

    Parameters
    ----------
    controller : ControllerBatch
        The M controllers.
    codes : ndarray
        Their kernel branches (:func:`kernel_codes`).

    Returns
    -------
    tuple
        The nested tuple of columns.
    """
    c = controller
    m = len(c)
    shared = _columns(c.lam, c.x_desired[:, 0], c.x_desired[:, 1], c.xi, c.theta,
                      c.alpha2_hat, c.alpha3_hat, c.b, c.control_period * c.adaptation_rate,
                      c.output_bound, c.force_limit, np.full(m, c.control_period))

    def law(name: str, params) -> tuple:
        return _columns(*(np.broadcast_to(c.law_column(f'{name}.{p}'), (m,)) for p in params))

    return (codes, shared, law('smc', ('switching_gain', 'boundary_layer')),
            law('pid', ('kp', 'kd', 'ki', 'integral_limit')),
            law('fuzzy_smc', ('switching_gain', 'boundary_layer')))


def kernel_codes(controller: ControllerBatch) -> np.ndarray:
    """Return each scenario's branch in the compiled kernel (``ControlLaw.KERNEL``), or -1.

    -1: the scenario's law has no compiled form; it runs through the scalar core. Only the
    built-in laws have one (a plugin's KERNEL is refused by the registry).
    """
    table = np.array([cls.KERNEL if registry.BUILTIN.get(name) is cls else -1
                      for name, cls in registry.registered().items()], dtype=np.int64)
    return table[controller.mode.astype(np.int64)]


def _run_scalar(plant: PlantBatch, controller: ControllerBatch, i: int, periods: float,
                theorem: bool, metrics: Dict[str, np.ndarray], final: np.ndarray,
                outputs: np.ndarray) -> None:
    """Run scenario ``i`` through the scalar core (its law's ``step``); results into row i."""
    cfg = controller.config(i)
    config = plant.config(i)
    ctl = Controller(cfg)
    traj = simulate(config, ctl, periods)
    row = compute_metrics(traj.x, traj.force, cfg.x_desired[0], traj.diverged_tau)
    if theorem:
        row.update(theorem_numbers(traj, config, cfg))
    for k, v in row.items():
        metrics[k][i] = np.nan if v is None else v
    final[i] = traj.x[-1], traj.x_dot[-1]
    outputs[i] = ctl.rule_outputs()


def scalar_reference(plant: PlantBatch, controller: ControllerBatch, i: int,
                     periods: float) -> Dict[str, float]:
    """Return the metrics of scenario ``i`` run by the scalar core.

    compute_metrics(closed_loop.simulate(...)): the reference :func:`simulate_batch` must
    reproduce.

    Parameters
    ----------
    plant : PlantBatch
        The plants.
    controller : ControllerBatch
        The controllers.
    i : int
        Index of the scenario.
    periods : float
        Forcing periods 2 pi / Omega to run.

    Returns
    -------
    dict
        The :data:`metrics.METRIC_KEYS` and :data:`metrics.DIVERGENCE_KEYS`.
    """
    cfg = controller.config(i)
    traj = simulate(plant.config(i), Controller(cfg), periods)
    return compute_metrics(traj.x, traj.force, cfg.x_desired[0], traj.diverged_tau)
