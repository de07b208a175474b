"""Vectorized closed loop over M scenarios at once, with metrics computed on the fly.

:func:`simulate_batch` runs M plants (:class:`truss_plant.core.batch.PlantBatch`) under M
controllers (:class:`~fuzzy_fl_controller.core.controller_batch.ControllerBatch`, both
importable from here) in a numba kernel and returns a
:class:`~fuzzy_fl_controller.core.controller_batch.BatchResult`.

The arithmetic is not repeated here: the plant steps with
:func:`truss_plant.core.integrator.rk4_step` on arrays of shape (M,), and the controller
calls the functions of :mod:`control_law` (gains, nominal_dynamics, feedback_force, saturate,
adapt) and :func:`fuzzy.rule_interval` with arrays, the same functions the scalar core calls
with floats:

* sampling: u is computed at every ``decimation``-th plant step from the sampled state and held
  (zero-order hold) over the next ``decimation`` steps (:func:`closed_loop.simulate`);
* controller (:meth:`control_law.FuzzyFeedbackLinearization.compute`): in mode 'off' u = 0;
  in 'fl' d_hat = 0; in 'fuzzy' the configured D_hat; in 'adaptive' D_hat(0) = 0, adapted
  after each sample;
* metrics (:func:`metrics.compute_metrics`), streamed: over the samples k >= N // 2,
  max_abs_error, rms_error, mean_error (e = x - x_d), rms_force, max_abs_force, with
  force[k] the force applied up to sample k (``TrussSimulator.last_step_force``); over the
  whole run snap_through_count; and x_final = x[N - 1]. No trajectory is stored.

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

import functools
import hashlib
import math
import os
import sys
from typing import Callable, Dict, NamedTuple, Optional, Tuple

import numpy as np

from fuzzy_fl_controller.core import fuzzy
from fuzzy_fl_controller.core.closed_loop import simulate
from fuzzy_fl_controller.core.control_law import (
    MODES,
    ControllerConfig,
    FuzzyFeedbackLinearization,
)
from fuzzy_fl_controller.core.controller_batch import BatchResult, ControllerBatch
from fuzzy_fl_controller.core.metrics import METRIC_KEYS, compute_metrics, theorem_bounds
from truss_plant.core.batch import PlantBatch
from truss_plant.core.model import decimation

__all__ = ['BatchResult', 'ControllerBatch', 'PlantBatch', 'Progress', 'excitation_table',
           'load_kernel', 'scalar_reference', 'simulate_batch']

Progress = Callable[[int, int], None]


@functools.cache
def _compiled_kernel():
    """Build the numba kernel of the closed loop, one scenario after another (once a process).

    The kernel does not re-write the arithmetic: numba compiles the very functions the
    scalar core runs (``register_jitable``): rk4_step_forced, equation_of_motion,
    restoring_force, stress, gains, nominal_dynamics, feedback_force, adapt. Only the three
    helpers that dispatch on the argument type in Python (model.sqrt, control_law.saturate,
    fuzzy.rule_interval) get their float branch as the compiled implementation. No fastmath:
    IEEE operations in the order written (no fused multiply-add), ``math.sin`` of libm for the
    table of the excitation; so every scenario reproduces the scalar core to the last bit.
    """
    import numba
    from numba.extending import overload, register_jitable

    from fuzzy_fl_controller.core import closed_loop, control_law
    from truss_plant.core import integrator, model
    numba.config.CACHE_DIR = _cache_dir((model, integrator, control_law, fuzzy, closed_loop,
                                         sys.modules[__name__]))

    @overload(model.sqrt)
    def _sqrt(value):
        return lambda value: math.sqrt(value)

    @overload(control_law.saturate)
    def _saturate(value, limit):
        return lambda value, limit: min(max(value, -limit), limit)

    @overload(fuzzy.rule_interval)
    def _rule_interval(s, centers):
        def impl(s, centers):
            n = len(centers)
            if s <= centers[0]:
                return 0, 0.0
            if s >= centers[n - 1]:
                return n - 2, 1.0
            r = 0
            while centers[r + 1] <= s:                # bisect_right - 1
                r += 1
            return r, (s - centers[r]) / (centers[r + 1] - centers[r])
        return impl

    for f in (model.stress, model.restoring_force, model.equation_of_motion,
              integrator.rk4_step_forced, control_law.gains, control_law.nominal_dynamics,
              control_law.feedback_force, control_law.adapt, control_law.error_dynamics,
              closed_loop.disturbance):
        register_jitable(f)
    disturbance_, eom_, error_dynamics_ = (closed_loop.disturbance, model.equation_of_motion,
                                           control_law.error_dynamics)
    rk4 = integrator.rk4_step_forced
    gains_, f_hat_, force_, saturate_, adapt_ = (
        control_law.gains, control_law.nominal_dynamics, control_law.feedback_force,
        control_law.saturate, control_law.adapt)
    rule_interval = fuzzy.rule_interval
    truss = _ScenarioTruss
    off, adaptive = MODES.index('off'), MODES.index('adaptive')

    @numba.njit(nogil=True, cache=True)
    def kernel(pl, ct, d, centers, sines, h, n, n_dec, theorem, out, final):
        """Run the closed loop of the scenarios in ``pl``, ``ct``; results into ``out``.

        Structure of arrays: per step, one loop over the scenarios (independent, so the CPU
        overlaps their dependency chains and LLVM may vectorize the plant's loop).
        """
        theta, gamma, xi, b, alpha2, alpha3, x, v = pl
        mode, lam, x_d, x_d_dot, xi_h, th_h, a2_h, a3_h, b_h, rate, bound, limit = ct
        sin0, sin_mid, sin_end = sines
        sum_e, sum_e2, sum_u2, max_u, e_max, e_min, snaps, x_out, eps, e_dot_max, resid = out
        m = len(theta)
        half = n // 2
        u = np.zeros(m)
        d_hat_held = np.zeros(m)
        last_neg = np.empty(m, dtype=np.bool_)
        seen = np.empty(m, dtype=np.bool_)
        for i in range(m):
            sum_e[i] = sum_e2[i] = sum_u2[i] = max_u[i] = snaps[i] = 0.0
            e_max[i], e_min[i] = -np.inf, np.inf
            eps[i] = e_dot_max[i] = resid[i] = 0.0
            last_neg[i] = x[i] < 0.0
            seen[i] = x[i] != 0.0
        next_control = 0
        for k in range(n):
            for i in range(m):                 # snap-through count: sign changes, x != 0
                xi_ = x[i]
                if xi_ != 0.0:
                    neg = xi_ < 0.0
                    if seen[i] and neg != last_neg[i]:
                        snaps[i] += 1.0
                    last_neg[i] = neg
                    seen[i] = True
            if k >= half:
                for i in range(m):
                    e = x[i] - x_d[i]
                    sum_e[i] += e
                    e_max[i] = max(e_max[i], e)
                    e_min[i] = min(e_min[i], e)
                    sum_e2[i] += e * e
            if k == next_control:
                next_control += n_dec
                held = min(k + n_dec, n - 1) - max(k + 1, half) + 1
                for i in range(m):
                    k0, k1 = gains_(lam[i])
                    error = x[i] - x_d[i]
                    error_dot = v[i] - x_d_dot[i]
                    s = k1 * error_dot + k0 * error
                    r, w = rule_interval(s, centers)
                    psi_lo = 1.0 - w
                    d_hat = psi_lo * d[i, r] + w * d[i, r + 1]
                    if mode[i] == off:
                        ui = 0.0
                    else:
                        ui = force_(f_hat_(x[i], v[i], xi_h[i], th_h[i], a2_h[i], a3_h[i],
                                           b_h[i]), error, error_dot, k0, k1, d_hat)
                    ui = saturate_(ui, limit[i])
                    u[i] = ui
                    d_hat_held[i] = d_hat
                    if mode[i] == adaptive:
                        d[i, r] = adapt_(d[i, r], rate[i], s, psi_lo, bound[i])
                        d[i, r + 1] = adapt_(d[i, r + 1], rate[i], s, w, bound[i])
                    if held > 0:
                        sum_u2[i] += held * (ui * ui)
                        max_u[i] = max(max_u[i], abs(ui))
            if theorem and k >= half:  # Theorem 1 (metrics.theorem_metrics), streamed
                for i in range(m):
                    p = truss(theta[i], gamma[i], xi[i], b[i], alpha2[i], alpha3[i])
                    forcing = gamma[i] * sin0[k]
                    error = x[i] - x_d[i]
                    error_dot = v[i] - x_d_dot[i]
                    dd = disturbance_(forcing, x[i], v[i], p, xi_h[i], th_h[i], a2_h[i],
                                      a3_h[i], b_h[i]) - d_hat_held[i]
                    eps[i] = max(eps[i], abs(dd))
                    e_dot_max[i] = max(e_dot_max[i], abs(error_dot))
                    if k < n - 1:
                        k0, k1 = gains_(lam[i])
                        x_ddot = eom_(forcing, x[i], v[i], u[i], p)
                        resid[i] = max(resid[i], abs(error_dynamics_(x_ddot, error, error_dot,
                                                                     k0, k1) - dd))
            if k < n - 1:              # the state after the last step is never sampled
                s0, s1, s2 = sin0[k], sin_mid[k], sin_end[k]
                for i in range(m):
                    p = truss(theta[i], gamma[i], xi[i], b[i], alpha2[i], alpha3[i])
                    g = gamma[i]
                    x[i], v[i] = rk4(x[i], v[i], u[i], h, p, g * s0, g * s1, g * s2)
        count = n - half
        for i in range(m):
            e_max[i] = max(e_max[i], -e_min[i])
            sum_e2[i] = math.sqrt(sum_e2[i] / count)
            sum_e[i] = sum_e[i] / count
            sum_u2[i] = math.sqrt(sum_u2[i] / count)
            x_out[i] = x[i]
            final[i, 0] = x[i]
            final[i, 1] = v[i]

    return kernel


def load_kernel() -> None:
    """Compile the kernel, or load it from the cache, now (a worker's start-up).

    Runs one scenario of the default configuration for a hundredth of a period.
    """
    from truss_plant.core.model import PlantConfig
    simulate_batch(PlantBatch.from_config(PlantConfig.from_dict({}), size=1),
                   ControllerBatch.from_config(ControllerConfig.from_dict({}), size=1), 0.01)


def _cache_dir(modules) -> str:
    """Return where numba caches the compiled kernel: a directory named by a hash of sources.

    numba checks only the kernel's own file for changes; the kernel inlines functions of
    other modules, so the cache is keyed by all of them: a change to any (say the restoring
    force) compiles afresh. Base: $TRUSS_NUMBA_CACHE, else ~/.cache/truss_fuzzy_fl/numba.
    """
    digest = hashlib.sha256()
    for module in modules:
        with open(module.__file__, 'rb') as f:
            digest.update(f.read())
    base = os.environ.get('TRUSS_NUMBA_CACHE') or os.path.join(
        os.path.expanduser('~'), '.cache', 'truss_fuzzy_fl', 'numba')
    return os.path.join(base, digest.hexdigest()[:16])


class _ScenarioTruss(NamedTuple):
    """One scenario's plant parameters inside the compiled kernel (the fields rk4 reads)."""

    theta: float
    gamma: float
    xi: float
    b: float
    alpha2: float
    alpha3: float


def excitation_table(omega: float, h: float, n: int) -> Tuple[np.ndarray, ...]:
    """Return sin(Omega tau) at rk4_step's stage times tau = k h, k h + h/2, k h + h.

    Computed with ``math.sin`` and the expressions of rk4_step (tau = k h; tau + 0.5 h;
    tau + h), shared by all scenarios of a batch.

    Parameters
    ----------
    omega : float
        Forcing frequency Omega.
    h : float
        Plant step in units of tau.
    n : int
        Number of steps k = 0 .. n - 1.

    Returns
    -------
    tuple of ndarray
        Three arrays of shape (n,): at the start, the middle and the end of each step.
    """
    taus = [k * h for k in range(n)]
    hh = 0.5 * h
    return tuple(np.array([math.sin(omega * t) for t in ts]) for ts in
                 (taus, [t + hh for t in taus], [t + h for t in taus]))


def simulate_batch(plant: PlantBatch, controller: ControllerBatch, periods: float,
                   progress: Optional[Progress] = None,
                   chunk: int = 1024, theorem: bool = False) -> BatchResult:
    """Run the closed loop of M scenarios for ``periods`` forcing periods; metrics streamed.

    Same timing as :func:`closed_loop.simulate`: samples k = 0 .. N - 1 (N =
    round(2 periods plant_rate_factor)), the controller at every k multiple of the decimation,
    its force held over the next decimation steps; force[k] is the force applied up to sample
    k. Runs the compiled kernel (:func:`_compiled_kernel`; the first call in a process
    compiles it or loads it from the cache) over ``chunk`` scenarios at a time.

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
        Metrics, final states and rule outputs of every scenario.

    Raises
    ------
    ValueError
        If the batches are empty or differ in size or Omega, or the rates are not an integer
        multiple.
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
    kernel = _compiled_kernel()
    outputs = np.zeros((m, len(controller.fuzzy_centers)))
    fuzzy_mode = controller.mode == MODES.index('fuzzy')
    outputs[fuzzy_mode] = controller.fuzzy_outputs[fuzzy_mode]
    pl = tuple(np.ascontiguousarray(a, dtype=float) for a in (
        plant.theta, plant.gamma, plant.xi, plant.b, plant.alpha2, plant.alpha3,
        plant.initial_state[:, 0], plant.initial_state[:, 1]))
    c = controller
    ct = (c.mode.astype(np.int64),) + tuple(np.ascontiguousarray(a, dtype=float) for a in (
        c.lam, c.x_desired[:, 0], c.x_desired[:, 1], c.xi, c.theta, c.alpha2_hat,
        c.alpha3_hat, c.b, c.control_period * c.adaptation_rate, c.output_bound,
        c.force_limit))
    centers = np.array(c.fuzzy_centers, dtype=float)
    sines = excitation_table(plant.omega, h, n)
    # kernel outputs: sum_e -> mean_error, sum_e2 -> rms_error, sum_u2 -> rms_force, max_u,
    # e_max -> max_abs_error, e_min (work), snaps, x_final
    out = tuple(np.empty(m) for _ in range(11))
    final = np.empty((m, 2))
    for a in range(0, m, chunk):
        b = min(a + chunk, m)
        pl_chunk = tuple(col[a:b].copy() for col in pl)        # x, v are stepped in place
        kernel(pl_chunk, tuple(col[a:b] for col in ct), outputs[a:b], centers, sines, h, n,
               n_dec, theorem, tuple(o[a:b] for o in out), final[a:b])
        if progress is not None:
            progress(b, m)
    sum_e, sum_e2, sum_u2, max_u, e_max, _, snaps, x_final, eps, e_dot_max, resid = out
    metrics = {'max_abs_error': e_max, 'rms_error': sum_e2, 'mean_error': sum_e,
               'rms_force': sum_u2, 'max_abs_force': max_u,
               'snap_through_count': snaps.astype(np.int64), 'x_final': x_final}
    assert tuple(metrics) == METRIC_KEYS
    if theorem:
        bound_x, bound_x_dot = theorem_bounds(eps, controller.lam)
        metrics.update(epsilon=eps, bound_x=bound_x, bound_x_dot=bound_x_dot,
                       max_abs_error_dot=e_dot_max, sampled_loop_residual=resid,
                       theorem_holds=(e_max <= bound_x) & (e_dot_max <= bound_x_dot))
    return BatchResult(metrics, final, outputs)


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
        The :data:`metrics.METRIC_KEYS`.
    """
    cfg = controller.config(i)
    traj = simulate(plant.config(i), FuzzyFeedbackLinearization(cfg), periods)
    return compute_metrics(traj.x, traj.force, cfg.x_desired[0])
