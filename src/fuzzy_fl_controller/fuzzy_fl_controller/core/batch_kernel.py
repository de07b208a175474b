"""The compiled kernel of the batch engine: the closed loop of M scenarios in numba.

:func:`compiled_kernel` builds it (once a process; numba caches it on disk under
:func:`_cache_dir`) from the very functions the scalar core runs, and
:func:`excitation_table` gives it sin(Omega tau) at the stage times of every step;
:func:`fuzzy_fl_controller.core.batch.simulate_batch` is its one caller.

Besides the metrics, the kernel finds where each scenario diverged, with the plant core's
one test (:func:`truss_plant.core.divergence.within_bound`) on every sample k, branch-free,
in the loop that reads the states at the start of each step (the snap-through count; in the
RK4 loop the same test costs some 15 % at M = 10,000): ``diverged_at[i]`` =
min(diverged_at[i], k + n within), n when it never did. A diverged scenario goes on stepping
NaN (no branch); ``simulate_batch`` runs it again to its last sample before, for the metrics
of the part before. A force that is not finite before saturation is the safe command, zero
force, as in the node and the scalar core
(:func:`fuzzy_fl_controller.core.safety.checked_output`). Nothing here imports rclpy.
"""

import functools
import hashlib
import math
import os
import sys
from typing import NamedTuple, Tuple

import numpy as np

from fuzzy_fl_controller.core import batch_laws, fuzzy
from fuzzy_fl_controller.core.laws import paper, peers

EXCITATION_BYTES_PER_STEP = 24     # excitation_table: 3 float64


@functools.cache
def compiled_kernel():
    """Build the numba kernel of the closed loop, one scenario after another (once a process).

    The kernel does not re-write the arithmetic: numba compiles the very functions the
    scalar core runs (``register_jitable``): rk4_step_forced, equation_of_motion,
    restoring_force, stress, within_bound, and the laws' arithmetic of :mod:`control_law`
    (gains, nominal_dynamics, feedback_force, adapt, sliding_surface, switching_term,
    sliding_force, pid_force, integrate_error), called through the control step of each law
    in :mod:`batch_laws`, with the rules' pair of :func:`fuzzy.rule_pair`. Only the two helpers
    that dispatch on the argument type in Python (model.sqrt, control_law.saturate) get their
    float branch as the compiled implementation. No fastmath: IEEE operations in the order
    written (no fused multiply-add, no reassociation), ``math.sin`` of libm for the table of
    the excitation; so every scenario reproduces the scalar core to the last bit.
    ``error_model='numpy'``: a division by zero gives inf or NaN as IEEE (and numpy) does,
    instead of a test and a Python exception (the parameters' checks keep every divisor of
    the model and the laws from zero, so the scalar core never gets there either), and the
    loops over the scenarios have no branch out, so LLVM vectorizes them (the plant's RK4,
    the model part f_hat of the laws, the snap-through and divergence tests, written as
    selects).
    """
    import numba
    from numba.extending import overload, register_jitable

    from fuzzy_fl_controller.core import closed_loop, control_law
    from truss_plant.core import divergence, integrator, model
    numba.config.CACHE_DIR = _cache_dir((model, integrator, divergence, control_law, fuzzy,
                                         closed_loop, paper, peers, batch_laws,
                                         sys.modules[__name__]))

    @overload(model.sqrt)
    def _sqrt(value):
        return lambda value: math.sqrt(value)

    @overload(control_law.saturate)
    def _saturate(value, limit):
        return lambda value, limit: min(max(value, -limit), limit)

    for f in (model.stress, model.restoring_force, model.equation_of_motion,
              integrator.rk4_step_forced, control_law.gains, control_law.combined_error,
              control_law.nominal_dynamics,
              control_law.feedback_force, control_law.adapt, control_law.error_dynamics,
              control_law.boundary_sat, control_law.sliding_surface,
              control_law.switching_term, control_law.sliding_force, control_law.pid_force,
              control_law.integrate_error, fuzzy.rule_pair, batch_laws.fuzzy_pair,
              batch_laws.adapt_pair,
              batch_laws.paper_step, batch_laws.sliding_step, batch_laws.pid_step,
              closed_loop.disturbance, divergence.within_bound):
        register_jitable(f)
    disturbance_, eom_, error_dynamics_ = (closed_loop.disturbance, model.equation_of_motion,
                                           control_law.error_dynamics)
    rk4 = integrator.rk4_step_forced
    gains_, f_hat_, saturate_ = control_law.gains, control_law.nominal_dynamics, \
        control_law.saturate
    paper_, sliding_, pid_ = batch_laws.paper_step, batch_laws.sliding_step, batch_laws.pid_step
    within = divergence.within_bound
    truss = _ScenarioTruss
    off, adaptive = paper.Off.KERNEL, paper.AdaptiveFuzzyFL.KERNEL
    smc, pid, fuzzy_smc = peers.SlidingMode.KERNEL, peers.Pid.KERNEL, \
        peers.FuzzySlidingMode.KERNEL

    @numba.njit(nogil=True, cache=True, error_model='numpy')
    def kernel(pl, ct, d, centers, sines, h, n, n_dec, theorem, out, final, diverged_at):
        """Run the closed loop of the scenarios in ``pl``, ``ct``; results into ``out``.

        Structure of arrays: per step, one loop over the scenarios (independent, so the CPU
        overlaps their dependency chains and LLVM may vectorize the plant's loop).
        ``diverged_at[i]``: the first sample K whose state is not within the divergence
        bound, or n.
        """
        theta, gamma, xi, b, alpha2, alpha3, x, v = pl
        mode, shared, (smc_gain, smc_layer), (kp, kd, ki, i_limit), (fs_gain, fs_layer) = ct
        lam, x_d, x_d_dot, xi_h, th_h, a2_h, a3_h, b_h, rate, bound, limit, period = shared
        sin0, sin_mid, sin_end = sines
        sum_e, sum_e2, sum_u2, max_u, e_max, e_min, snaps, x_out, eps, e_dot_max, resid = out
        m = len(theta)
        half = n // 2
        u = np.zeros(m)
        d_hat_held = np.zeros(m)
        integral = np.zeros(m)             # mode pid's I
        f_hats = np.empty(m)               # f_hat(x, x') at the control instant (pid: unused)
        u_raw = np.empty(m)                # the laws' forces before saturation
        starts = [0]                       # runs of scenarios of one law (simulate_batch
        for i in range(1, m):              # orders them by law)
            if mode[i] != mode[i - 1]:
                starts.append(i)
        starts.append(m)
        group_start = np.array(starts)
        group_code = mode[group_start[:-1]]
        last_neg = np.empty(m, dtype=np.bool_)
        seen = np.empty(m, dtype=np.bool_)
        for i in range(m):
            sum_e[i] = sum_e2[i] = sum_u2[i] = max_u[i] = snaps[i] = 0.0
            e_max[i], e_min[i] = -np.inf, np.inf
            eps[i] = e_dot_max[i] = resid[i] = 0.0
            last_neg[i] = x[i] < 0.0
            seen[i] = x[i] != 0.0
            diverged_at[i] = n             # the initial state is within (PlantBatch)
        next_control = 0
        for k in range(n):
            for i in range(m):                 # snap-through count: sign changes, x != 0
                xi_ = x[i]                     # and the divergence test of sample k, as
                diverged_at[i] = min(diverged_at[i], k + n * within(xi_, v[i]))   # selects
                nonzero = xi_ != 0.0
                neg = xi_ < 0.0
                snaps[i] += 1.0 if nonzero and seen[i] and neg != last_neg[i] else 0.0
                last_neg[i] = neg if nonzero else last_neg[i]
                seen[i] = seen[i] or nonzero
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
                for i in range(m):             # the model-based part of every law, vectorized
                    f_hats[i] = f_hat_(x[i], v[i], xi_h[i], th_h[i], a2_h[i], a3_h[i], b_h[i])
                for g in range(len(group_code)):   # the law's step (batch_laws), per run
                    code, lo, hi = group_code[g], group_start[g], group_start[g + 1]
                    if code == pid:                    # of scenarios of one law: loops that
                        for i in range(lo, hi):        # LLVM compiles for that law alone
                            u_raw[i], integral[i] = pid_(x[i] - x_d[i], v[i] - x_d_dot[i],
                                                         integral[i], kp[i], kd[i], ki[i],
                                                         period[i], i_limit[i])
                            d_hat_held[i] = 0.0
                    elif code == smc:
                        for i in range(lo, hi):
                            u_raw[i], d_hat_held[i] = sliding_(
                                False, x[i] - x_d[i], v[i] - x_d_dot[i], lam[i], f_hats[i],
                                smc_gain[i], smc_layer[i], d[i], centers, rate[i], bound[i])
                    elif code == fuzzy_smc:
                        for i in range(lo, hi):
                            u_raw[i], d_hat_held[i] = sliding_(
                                True, x[i] - x_d[i], v[i] - x_d_dot[i], lam[i], f_hats[i],
                                fs_gain[i], fs_layer[i], d[i], centers, rate[i], bound[i])
                    elif code == adaptive:
                        for i in range(lo, hi):
                            u_raw[i], d_hat_held[i] = paper_(
                                True, True, x[i] - x_d[i], v[i] - x_d_dot[i], lam[i],
                                f_hats[i], d[i], centers, rate[i], bound[i])
                    elif code == off:
                        for i in range(lo, hi):
                            u_raw[i], d_hat_held[i] = paper_(
                                False, False, x[i] - x_d[i], v[i] - x_d_dot[i], lam[i],
                                f_hats[i], d[i], centers, rate[i], bound[i])
                    else:                              # fl and fuzzy
                        for i in range(lo, hi):
                            u_raw[i], d_hat_held[i] = paper_(
                                True, False, x[i] - x_d[i], v[i] - x_d_dot[i], lam[i],
                                f_hats[i], d[i], centers, rate[i], bound[i])
                for i in range(m):             # saturated; not finite: the safe command
                    ui = u_raw[i]              # (safety.checked_output)
                    ui = saturate_(ui, limit[i]) if math.isfinite(ui) else 0.0
                    u[i] = ui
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


def excitation_values(omega: float, h: float, n: int) -> Tuple[np.ndarray, ...]:
    """Return sin(Omega tau) at rk4_step's stage times tau = k h, k h + h/2, k h + h.

    The expressions of rk4_step (tau = k h; tau + 0.5 h; tau + h) with ``math.sin``, shared
    by all scenarios of a batch. Plain Python, and compiled as it stands by
    :func:`compiled_excitation` (numba calls libm's ``sin``, as ``math.sin`` does, unless it
    uses SVML: the suite checks the two agree bit for bit).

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
    start, mid, end = np.empty(n), np.empty(n), np.empty(n)
    hh = 0.5 * h
    for k in range(n):
        tau = k * h
        start[k] = math.sin(omega * tau)
        mid[k] = math.sin(omega * (tau + hh))
        end[k] = math.sin(omega * (tau + h))
    return start, mid, end


@functools.cache
def compiled_excitation():
    """Return :func:`excitation_values` compiled by numba (cached beside the kernel).

    Where numba uses Intel's SVML, LLVM may vectorize the loop with SVML's ``sin``, which is
    not libm's to the last bit: there the plain Python loop is returned instead.
    """
    import numba
    if numba.config.USING_SVML:
        return excitation_values
    compiled_kernel()                   # sets numba's cache directory
    return numba.njit(cache=True, error_model='numpy')(excitation_values)


def excitation_table(omega: float, h: float, n: int) -> Tuple[np.ndarray, ...]:
    """Return the table of :func:`excitation_values`, computed by the compiled loop."""
    return compiled_excitation()(float(omega), float(h), int(n))
