"""Vectorized closed loop over M scenarios at once, with metrics computed on the fly.

The arithmetic is the one of the scalar core, operation for operation, on numpy arrays of
shape (M,):

* plant: classical RK4 of x'' = gamma sin(Omega tau) - xi x' - g(x) + u (the nondimensional
  equation of motion, :mod:`truss_plant.model`), g(x) = x sigma_bar(eps)/r, r = sqrt(x^2 +
  b^2), eps = r - 1, sigma_bar = (theta - 1) eps - alpha2 eps^3 + alpha3 eps^5, with the
  excitation evaluated at the stage times and u held over the step
  (:func:`truss_plant.integrator.rk4_step`);
* sampling: u is computed at every ``decimation``-th plant step from the sampled state and held
  (zero-order hold) over the next ``decimation`` steps (:func:`closed_loop.simulate`);
* controller (:meth:`control_law.FuzzyFeedbackLinearization.compute`): gains k = [lambda^2,
  2 lambda] (eq. binom), e = x - x_d, s = k1 e' + k0 e, f_hat = -xi_hat x' - g_hat(x),
  u = -f_hat + x_d'' - k0 e - k1 e' (eq. lawfl) minus d_hat(s) = D_hat^T Psi(s) (eq. lawfuzzy,
  eq. dcvector) with the triangular/trapezoidal activations of :mod:`fuzzy`, saturated at
  |u| <= u_max; in mode 'adaptive' D_hat(0) = 0 and D_hat_r += T_c vartheta s psi_r(s) after
  each sample, projected onto |D_hat_r| <= D_max;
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
shared by all scenarios); what differs is the summation order of the metrics (streamed here,
pairwise in ``np.mean``) and, in the variational equation only, numpy's power/log/hypot
against libm's, a few units in the last place.

Also here: the uncontrolled truss vectorized over M parameter sets, for the bifurcation
diagram (the stroboscopic Poincare map x(2 pi n / Omega)) and the largest Lyapunov exponent
(Benettin's method on the variational equation, as :mod:`truss_plant.chaos`).

Nothing here imports rclpy.
"""

from dataclasses import dataclass, replace
import math
from typing import Callable, Dict, Optional, Sequence, Tuple

import numpy as np

from fuzzy_fl_controller.closed_loop import simulate
from fuzzy_fl_controller.control_law import (CONTROLLER_PARAMS, MODES, ControllerConfig,
                                             FuzzyFeedbackLinearization)
from fuzzy_fl_controller.metrics import METRIC_KEYS, compute_metrics
from truss_plant.model import PLANT_PARAMS, PlantConfig, TrussParams, decimation
from truss_plant.parameters import ParameterError, ParamSpec

Progress = Callable[[int, int], None]

_PLANT_SPECS = {s.name: s for s in PLANT_PARAMS}
_CONTROLLER_SPECS = {s.name: s for s in CONTROLLER_PARAMS}
_CONTROLLER_SPECS['lam'] = _CONTROLLER_SPECS['lambda']


def _check(spec: ParamSpec, values: np.ndarray, owner: str) -> None:
    """Vectorized range check of every element against the parameter specification."""
    v = np.asarray(values, dtype=float)
    bad = ~np.isfinite(v)
    if spec.minimum is not None:
        bad |= (v <= spec.minimum) if spec.exclusive_minimum else (v < spec.minimum)
    if spec.maximum is not None:
        bad |= v > spec.maximum
    if bad.any():
        i = np.flatnonzero(bad.reshape(len(v), -1).any(axis=1))[0]
        raise ParameterError(spec.name, v[i].tolist(),
                             f'{spec.accepted()} ({owner}, scenario {i})')


def _column(value, size: int, name: str, width: Optional[int] = None) -> np.ndarray:
    """``value`` broadcast to a fresh float array of shape (size,) or (size, width)."""
    shape = (size,) if width is None else (size, width)
    try:
        return np.array(np.broadcast_to(np.asarray(value, dtype=float), shape))
    except ValueError:
        raise ValueError(f'{name}: cannot broadcast shape {np.shape(value)} to {shape}') \
            from None


def _size(overrides: dict, size: Optional[int], per_row: Sequence[str]) -> int:
    """Batch size M from ``size`` or from the first array-valued override."""
    if size is not None:
        return int(size)
    for name, value in overrides.items():
        shape = np.shape(value)
        if name in per_row:
            if len(shape) == 2:
                return shape[0]
        elif len(shape) == 1 and not (name == 'mode' and isinstance(value, str)):
            return shape[0]
    return 1


@dataclass(frozen=True)
class PlantBatch:
    """M truss plants (field names as :class:`truss_plant.model.PlantConfig`).

    theta, gamma, xi, b, alpha2, alpha3: shape (M,); initial_state: shape (M, 2) = [x(0),
    x'(0)]; omega (Omega) and plant_rate_factor are shared (they fix the step h).
    """

    theta: np.ndarray
    gamma: np.ndarray
    xi: np.ndarray
    b: np.ndarray
    alpha2: np.ndarray
    alpha3: np.ndarray
    initial_state: np.ndarray
    omega: float
    plant_rate_factor: float

    _PER_SCENARIO = ('theta', 'gamma', 'xi', 'b', 'alpha2', 'alpha3')

    @classmethod
    def from_config(cls, plant: PlantConfig, size: Optional[int] = None,
                    **overrides) -> 'PlantBatch':
        """``size`` copies of ``plant`` with per-scenario ``overrides`` (scalars or arrays).

        The batch size is ``size`` or the length of the array overrides. Values are checked
        against the plant's parameter specifications (ParameterError names the scenario).
        """
        unknown = set(overrides) - set(cls._PER_SCENARIO) - {'initial_state'}
        if unknown:
            raise ValueError(f'PlantBatch: unknown or shared parameter(s) {sorted(unknown)}; '
                             f'per scenario: {cls._PER_SCENARIO + ("initial_state",)}')
        m = _size(overrides, size, ('initial_state',))
        t = plant.truss
        cols = {k: _column(overrides.get(k, getattr(t, k)), m, k) for k in cls._PER_SCENARIO}
        cols['initial_state'] = _column(overrides.get('initial_state', plant.initial_state),
                                        m, 'initial_state', 2)
        batch = cls(omega=t.omega, plant_rate_factor=plant.plant_rate_factor, **cols)
        batch.validate()
        return batch

    def validate(self) -> None:
        """Raise ParameterError if any scenario has a value outside its accepted range."""
        for k in self._PER_SCENARIO + ('initial_state',):
            _check(_PLANT_SPECS[k], getattr(self, k), 'truss_plant')
            if len(getattr(self, k)) != len(self):
                raise ValueError(f'PlantBatch.{k} has {len(getattr(self, k))} rows, '
                                 f'theta has {len(self)}')
        for k in ('omega', 'plant_rate_factor'):
            _check(_PLANT_SPECS[k], np.array([getattr(self, k)]), 'truss_plant')

    def __len__(self) -> int:
        return len(self.theta)

    @property
    def step_size(self) -> float:
        """RK4 step h = pi / (plant_rate_factor Omega), as PlantConfig.step_size."""
        return math.pi / (self.plant_rate_factor * self.omega)

    def take(self, index) -> 'PlantBatch':
        """The scenarios ``index`` (slice, integer or boolean array) as a new batch."""
        per = {k: np.atleast_1d(getattr(self, k)[index]) for k in self._PER_SCENARIO}
        per['initial_state'] = np.atleast_2d(self.initial_state[index])
        return replace(self, **per)

    def config(self, i: int) -> PlantConfig:
        """Scenario ``i`` as a scalar-core PlantConfig."""
        values = {k: float(getattr(self, k)[i]) for k in self._PER_SCENARIO}
        truss = TrussParams(omega=self.omega, **values)
        return PlantConfig(truss, tuple(float(v) for v in self.initial_state[i]),
                           self.plant_rate_factor)


@dataclass(frozen=True)
class ControllerBatch:
    """M controllers (field names as :class:`control_law.ControllerConfig`).

    mode: shape (M,) integer index into ``control_law.MODES``; lam (lambda), alpha2_hat,
    alpha3_hat, theta, b, xi (the estimates used in f_hat), adaptation_rate (vartheta),
    output_bound (D_max), force_limit (u_max): shape (M,); x_desired: (M, 2) = [x_d, x_d'];
    fuzzy_outputs: (M, N) rule outputs D_hat of mode 'fuzzy'. Shared: omega,
    control_rate_factor and fuzzy_centers (C, N values).
    """

    mode: np.ndarray
    lam: np.ndarray
    alpha2_hat: np.ndarray
    alpha3_hat: np.ndarray
    theta: np.ndarray
    b: np.ndarray
    xi: np.ndarray
    x_desired: np.ndarray
    adaptation_rate: np.ndarray
    output_bound: np.ndarray
    force_limit: np.ndarray
    fuzzy_outputs: np.ndarray
    omega: float
    control_rate_factor: float
    fuzzy_centers: Tuple[float, ...]

    _PER_SCENARIO = ('lam', 'alpha2_hat', 'alpha3_hat', 'theta', 'b', 'xi', 'adaptation_rate',
                     'output_bound', 'force_limit')
    _ROWS = ('x_desired', 'fuzzy_outputs')

    @classmethod
    def from_config(cls, controller: ControllerConfig, size: Optional[int] = None,
                    **overrides) -> 'ControllerBatch':
        """``size`` copies of ``controller`` with per-scenario ``overrides``.

        ``mode`` may be one name of ``MODES`` or a sequence of names (or of their indices).
        Values are checked against the controller's parameter specifications.
        """
        allowed = set(cls._PER_SCENARIO) | set(cls._ROWS) | {'mode'}
        unknown = set(overrides) - allowed
        if unknown:
            raise ValueError(f'ControllerBatch: unknown or shared parameter(s) '
                             f'{sorted(unknown)}; per scenario: {sorted(allowed)}')
        m = _size(overrides, size, cls._ROWS)
        n_rules = len(controller.fuzzy_centers)
        cols = {k: _column(overrides.get(k, getattr(controller, k)), m, k)
                for k in cls._PER_SCENARIO}
        cols['x_desired'] = _column(overrides.get('x_desired', controller.x_desired), m,
                                    'x_desired', 2)
        cols['fuzzy_outputs'] = _column(overrides.get('fuzzy_outputs',
                                                      controller.fuzzy_outputs),
                                        m, 'fuzzy_outputs', n_rules)
        batch = cls(mode=mode_codes(overrides.get('mode', controller.mode), m),
                    omega=controller.omega, control_rate_factor=controller.control_rate_factor,
                    fuzzy_centers=tuple(controller.fuzzy_centers), **cols)
        batch.validate()
        return batch

    def validate(self) -> None:
        """Raise ParameterError/ValueError on out-of-range values or inconsistent shapes."""
        m = len(self)
        for k in self._PER_SCENARIO + self._ROWS:
            _check(_CONTROLLER_SPECS[k], getattr(self, k), 'fuzzy_fl_controller')
            if len(getattr(self, k)) != m:
                raise ValueError(f'ControllerBatch.{k} has {len(getattr(self, k))} rows, '
                                 f'mode has {m}')
        if self.fuzzy_outputs.shape != (m, len(self.fuzzy_centers)):
            raise ParameterError('fuzzy_outputs', self.fuzzy_outputs.shape,
                                 f'one output per centre ({len(self.fuzzy_centers)} values)')
        if not np.all(np.diff(self.fuzzy_centers) > 0) or len(self.fuzzy_centers) < 2:
            raise ParameterError('fuzzy_centers', list(self.fuzzy_centers),
                                 _CONTROLLER_SPECS['fuzzy_centers'].accepted())
        if self.mode.shape != (m,) or np.any((self.mode < 0) | (self.mode >= len(MODES))):
            raise ValueError(f'ControllerBatch.mode must be {m} indices into {MODES}')

    def __len__(self) -> int:
        return len(self.mode)

    @property
    def control_period(self) -> float:
        """T_c = pi / (control_rate_factor Omega), as ControllerConfig.control_period."""
        return math.pi / (self.control_rate_factor * self.omega)

    def take(self, index) -> 'ControllerBatch':
        """The scenarios ``index`` (slice, integer or boolean array) as a new batch."""
        per = {k: np.atleast_1d(getattr(self, k)[index])
               for k in self._PER_SCENARIO + ('mode',)}
        per.update({k: np.atleast_2d(getattr(self, k)[index]) for k in self._ROWS})
        return replace(self, **per)

    def config(self, i: int) -> ControllerConfig:
        """Scenario ``i`` as a scalar-core ControllerConfig."""
        return ControllerConfig(
            mode=MODES[int(self.mode[i])], omega=self.omega,
            control_rate_factor=self.control_rate_factor, fuzzy_centers=self.fuzzy_centers,
            x_desired=tuple(float(v) for v in self.x_desired[i]),
            fuzzy_outputs=tuple(float(v) for v in self.fuzzy_outputs[i]),
            **{k: float(getattr(self, k)[i]) for k in self._PER_SCENARIO})


def mode_codes(mode, size: int) -> np.ndarray:
    """Mode name(s) or index(es) as an int8 array of shape (size,) indexing ``MODES``."""
    values = [mode] if isinstance(mode, (str, int, np.integer)) else list(mode)
    codes = []
    for v in values:
        if isinstance(v, str):
            if v not in MODES:
                raise ParameterError('mode', v, 'one of ' + ', '.join(repr(m) for m in MODES))
            codes.append(MODES.index(v))
        else:
            codes.append(int(v))
    return np.array(np.broadcast_to(np.array(codes, dtype=np.int8), (size,)))


@dataclass
class BatchResult:
    """Per-scenario results of :func:`simulate_batch`.

    ``metrics``: the keys of ``metrics.METRIC_KEYS``, each an array of shape (M,)
    (snap_through_count as integers). ``final_state``: (M, 2) state [x, x'] at the last
    sample N - 1. ``rule_outputs``: (M, N_rules) D_hat in use after the run (the adapted ones
    in mode 'adaptive', the configured ones in 'fuzzy', zeros in 'off' and 'fl').
    """

    metrics: Dict[str, np.ndarray]
    final_state: np.ndarray
    rule_outputs: np.ndarray

    def row(self, i: int) -> Dict[str, float]:
        """Metrics of scenario ``i`` as a dict like ``metrics.compute_metrics`` returns."""
        return {k: (int(v[i]) if k == 'snap_through_count' else float(v[i]))
                for k, v in self.metrics.items()}


class _Truss:
    """RK4 stepping of M trusses in place (:func:`truss_plant.integrator.rk4_step`, vectorized).

    Work arrays are allocated once; every operation is written in the order of the scalar
    code so that each scenario reproduces ``rk4_step`` to the last bit.
    """

    def __init__(self, plant: PlantBatch):
        m = len(plant)
        self.h = plant.step_size
        self.omega = plant.omega
        self.gamma = plant.gamma.copy()
        self.xi = plant.xi.copy()
        self.th1 = plant.theta - 1.0             # (theta - 1), as in model.stress
        self.neg_a2 = -plant.alpha2              # -alpha2
        self.a3 = plant.alpha3.copy()
        self.bb = plant.b * plant.b              # b^2
        self.x = plant.initial_state[:, 0].copy()
        self.v = plant.initial_state[:, 1].copy()
        (self._r, self._eps, self._e2, self._g, self._t, self._fm, self._xs, self._vs,
         self._kv, self._ax, self._av) = (np.empty(m) for _ in range(11))

    def restoring_force(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        """g(x) = x sigma_bar(r - 1)/r into ``out`` (model.restoring_force, model.stress)."""
        return restoring_force_into(x, self.th1, self.neg_a2, self.a3, self.bb, out,
                                    self._r, self._eps, self._e2)

    def _accel(self, forcing, x, v, u, out):
        """x'' = forcing - xi x' - g(x) + u  (forcing = gamma sin(Omega tau), an array)."""
        g = self.restoring_force(x, self._g)
        np.multiply(self.xi, v, out=self._t)
        np.subtract(forcing, self._t, out=out)
        out -= g
        if u is not None:
            out += u
        return out

    def step(self, tau: float, u: Optional[np.ndarray]) -> None:
        """One RK4 step from tau with the force ``u`` held (None: u = 0, the uncontrolled truss).

        k1 = f(tau, y), k2 = f(tau + h/2, y + h/2 k1), k3 = f(tau + h/2, y + h/2 k2),
        k4 = f(tau + h, y + h k3), y <- y + h/6 (k1 + 2 k2 + 2 k3 + k4), y = (x, x').
        """
        h, om = self.h, self.omega
        hh = 0.5 * h
        x, v, xs, vs, kv, ax, av, fm, t = (self.x, self.v, self._xs, self._vs, self._kv,
                                           self._ax, self._av, self._fm, self._t)
        np.multiply(self.gamma, math.sin(om * (tau + hh)), out=fm)      # forcing_mid
        # stage 1: k1x = x', k1v into av (av accumulates k1v + 2 k2v + 2 k3v + k4v)
        np.multiply(self.gamma, math.sin(om * tau), out=av)
        self._accel(av, x, v, u, av)
        np.multiply(v, hh, out=xs)
        xs += x                                                          # x2 = x + hh k1x
        np.multiply(av, hh, out=vs)
        vs += v                                                          # v2 = v + hh k1v
        # stage 2: k2x = v2, k2v into kv
        self._accel(fm, xs, vs, u, kv)
        np.multiply(vs, 2.0, out=ax)
        ax += v                                                          # k1x + 2 k2x
        np.multiply(vs, hh, out=xs)
        xs += x                                                          # x3 = x + hh k2x
        np.multiply(kv, 2.0, out=t)
        av += t                                                          # k1v + 2 k2v
        np.multiply(kv, hh, out=vs)
        vs += v                                                          # v3 = v + hh k2v
        # stage 3: k3x = v3, k3v into kv
        self._accel(fm, xs, vs, u, kv)
        np.multiply(vs, 2.0, out=t)
        ax += t                                                          # ... + 2 k3x
        np.multiply(vs, h, out=xs)
        xs += x                                                          # x4 = x + h k3x
        np.multiply(kv, 2.0, out=t)
        av += t                                                          # ... + 2 k3v
        np.multiply(kv, h, out=vs)
        vs += v                                                          # v4 = v + h k3v
        # stage 4: k4x = v4, k4v into kv
        ax += vs                                                         # ... + k4x
        np.multiply(self.gamma, math.sin(om * (tau + h)), out=fm)
        self._accel(fm, xs, vs, u, kv)
        av += kv                                                         # ... + k4v
        h6 = h / 6.0
        ax *= h6
        x += ax
        av *= h6
        v += av


def restoring_force_into(x, th1, neg_a2, a3, bb, out, r, eps, e2):
    """g(x) = x sigma_bar(eps)/r, r = sqrt(x^2 + b^2), eps = r - 1, into ``out``.

    sigma_bar(eps) = eps ((theta - 1) + eps^2 (-alpha2 + alpha3 eps^2)) (model.stress), with
    th1 = theta - 1, neg_a2 = -alpha2, bb = b^2 given; ``r``, ``eps``, ``e2`` are work arrays
    (left holding r, eps and eps^2).
    """
    np.multiply(x, x, out=r)
    r += bb
    np.sqrt(r, out=r)
    np.subtract(r, 1.0, out=eps)
    np.multiply(eps, eps, out=e2)
    np.multiply(a3, e2, out=out)
    out += neg_a2
    out *= e2
    out += th1
    out *= eps                    # sigma_bar(eps)
    np.multiply(x, out, out=out)
    out /= r
    return out


class _Controller:
    """The sampled control law of M scenarios (FuzzyFeedbackLinearization.compute, vectorized).

    Holds the rule outputs D_hat of every scenario as one (M, N) array: the configured ones
    in mode 'fuzzy', zeros in 'off'/'fl' (d_hat = 0) and the adapted ones in 'adaptive'
    (D_hat(0) = 0).
    """

    def __init__(self, ctl: ControllerBatch):
        m = len(ctl)
        self.k0 = ctl.lam * ctl.lam                                      # k0 = lambda^2
        self.k1 = 2.0 * ctl.lam                                          # k1 = 2 lambda
        self.x_d = ctl.x_desired[:, 0].copy()
        self.x_d_dot = ctl.x_desired[:, 1].copy()
        self.neg_xi = -ctl.xi
        self.th1 = ctl.theta - 1.0
        self.neg_a2 = -ctl.alpha2_hat
        self.a3 = ctl.alpha3_hat.copy()
        self.bb = ctl.b * ctl.b
        self.rate = ctl.control_period * ctl.adaptation_rate             # T_c vartheta
        self.bound = ctl.output_bound.copy()
        self.neg_bound = -ctl.output_bound
        self.limit = ctl.force_limit.copy()
        self.neg_limit = -ctl.force_limit
        self.centers = np.asarray(ctl.fuzzy_centers, dtype=float)
        self.widths = self.centers[1:] - self.centers[:-1]               # C_r+1 - C_r
        n_rules = len(self.centers)
        self.off = ctl.mode == MODES.index('off')
        self.any_off = bool(self.off.any())
        adaptive = ctl.mode == MODES.index('adaptive')
        self.adaptive = np.flatnonzero(adaptive)
        self.outputs = np.zeros((m, n_rules))
        fuzzy = ctl.mode == MODES.index('fuzzy')
        self.outputs[fuzzy] = ctl.fuzzy_outputs[fuzzy]
        self._flat = self.outputs.reshape(-1)                            # a view
        self._row0 = np.arange(m) * n_rules
        self.all_adaptive = len(self.adaptive) == m
        self.u = np.zeros(m)
        self._r, self._eps, self._e2, self._g = (np.empty(m) for _ in range(4))
        self._work = tuple(np.empty(m) for _ in range(12))

    def compute(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Saturated force u of every scenario for the sampled (x, x'); then adapt D_hat.

        e = x - x_d, s = k1 e' + k0 e, Psi(s): psi_r = 1 - w, psi_r+1 = w with
        w = (s - C_r)/(C_r+1 - C_r) on [C_r, C_r+1) (1 at the trapezoid beyond an outer
        centre), d_hat = D_hat^T Psi, u = -f_hat - k0 e - k1 e' - d_hat (x_d'' = 0),
        u <- min(max(u, -u_max), u_max); adaptive: D_hat_r <- clip(D_hat_r + T_c vartheta s
        psi_r, -D_max, D_max).
        """
        e, e_dot, k0e, k1e, s, w, psi_lo, t, d_lo, d_hi, d_hat, u = self._work
        np.subtract(x, self.x_d, out=e)
        np.subtract(v, self.x_d_dot, out=e_dot)
        np.multiply(self.k0, e, out=k0e)
        np.multiply(self.k1, e_dot, out=k1e)
        np.add(k1e, k0e, out=s)                      # s = k1 e' + k0 e
        lo = np.searchsorted(self.centers, s, side='right')
        lo -= 1
        np.clip(lo, 0, len(self.centers) - 2, out=lo)
        np.take(self.centers, lo, out=t)
        np.subtract(s, t, out=w)
        np.take(self.widths, lo, out=t)
        w /= t
        np.clip(w, 0.0, 1.0, out=w)                  # borders: psi_1 = 1 or psi_N = 1
        np.subtract(1.0, w, out=psi_lo)
        lo += self._row0                             # flat index of D_hat[m, r]
        np.take(self._flat, lo, out=d_lo)
        lo += 1
        np.take(self._flat, lo, out=d_hi)
        np.multiply(psi_lo, d_lo, out=d_hat)
        np.multiply(w, d_hi, out=t)
        d_hat += t                                   # sum(psi_r D_hat_r): two rules fire
        g_hat = restoring_force_into(x, self.th1, self.neg_a2, self.a3, self.bb, self._g,
                                     self._r, self._eps, self._e2)
        np.multiply(self.neg_xi, v, out=u)
        u -= g_hat                                   # f_hat = -xi_hat x' - g_hat(x)
        np.negative(u, out=u)
        u -= k0e
        u -= k1e
        u -= d_hat
        if self.any_off:
            u[self.off] = 0.0
        np.maximum(u, self.neg_limit, out=u)
        np.minimum(u, self.limit, out=self.u)
        if self.all_adaptive:
            np.multiply(self.rate, s, out=t)         # T_c vartheta s
            for d, p in ((d_hi, w), (d_lo, psi_lo)):
                np.multiply(t, p, out=p)
                d += p
                np.maximum(d, self.neg_bound, out=d)
                np.minimum(d, self.bound, out=d)
                self._flat[lo] = d
                lo -= 1
        elif len(self.adaptive):
            a = self.adaptive
            gain = self.rate[a] * s[a]
            lo_a = lo[a]
            for idx, d, p in ((lo_a - 1, d_lo[a], psi_lo[a]), (lo_a, d_hi[a], w[a])):
                d = d + gain * p
                np.maximum(d, self.neg_bound[a], out=d)
                np.minimum(d, self.bound[a], out=d)
                self._flat[idx] = d
        return self.u


class _Snaps:
    """Streaming snap_through_count: sign changes of x, ignoring samples with x = 0."""

    def __init__(self, x0: np.ndarray):
        m = len(x0)
        self.count = np.zeros(m, dtype=np.int64)
        self.last_neg = np.signbit(x0)
        self.seen = x0 != 0.0                 # a non-zero sample has been seen
        self.all_seen = bool(self.seen.all())
        self._neg = np.empty(m, dtype=bool)
        self._flip = np.empty(m, dtype=bool)

    def sample(self, x: np.ndarray) -> None:
        """Count the change of sign of x against the last non-zero sample."""
        neg = np.signbit(x, out=self._neg)
        if self.all_seen and x.all():
            np.not_equal(neg, self.last_neg, out=self._flip)
            self.count += self._flip
            self._neg, self.last_neg = self.last_neg, neg
            return
        nonzero = x != 0.0
        self.count += (neg != self.last_neg) & nonzero & self.seen
        self.last_neg = np.where(nonzero, neg, self.last_neg)
        self.seen |= nonzero
        self.all_seen = bool(self.seen.all())


def simulate_batch(plant: PlantBatch, controller: ControllerBatch, periods: float,
                   progress: Optional[Progress] = None,
                   progress_every: int = 1000) -> BatchResult:
    """Closed loop of M scenarios for ``periods`` forcing periods; metrics streamed.

    Same timing as :func:`closed_loop.simulate`: samples k = 0 .. N - 1 (N =
    round(2 periods plant_rate_factor)), the controller at every k multiple of the decimation,
    its force held over the next decimation steps; force[k] is the force applied up to sample
    k. ``progress(k, N)`` is called every ``progress_every`` steps and at the end.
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
    truss = _Truss(plant)
    law = _Controller(controller)
    snaps = _Snaps(truss.x)
    h = truss.h
    half = n // 2
    x_d = law.x_d
    sum_e, sum_e2, sum_u2, max_u = (np.zeros(m) for _ in range(4))
    e_max = np.full(m, -np.inf)
    e_min = np.full(m, np.inf)
    e = np.empty(m)
    u = law.u
    for k in range(n):
        x = truss.x
        snaps.sample(x)
        if k >= half:
            np.subtract(x, x_d, out=e)
            sum_e += e
            np.maximum(e_max, e, out=e_max)
            np.minimum(e_min, e, out=e_min)
            e *= e
            sum_e2 += e
        if k % n_dec == 0:
            u = law.compute(x, truss.v)
            # this force is sample k+1 .. k+n_dec's force[]; count those in the last half
            held = min(k + n_dec, n - 1) - max(k + 1, half) + 1
            if held > 0:
                sum_u2 += held * (u * u)
                np.maximum(max_u, np.abs(u), out=max_u)
            if progress is not None and k % progress_every < n_dec:
                progress(k, n)
        if k < n - 1:                  # the state after the last step is never sampled
            truss.step(k * h, u)
    if progress is not None:
        progress(n, n)
    count = n - half
    metrics = {
        'max_abs_error': np.maximum(e_max, -e_min),
        'rms_error': np.sqrt(sum_e2 / count),
        'mean_error': sum_e / count,
        'rms_force': np.sqrt(sum_u2 / count),
        'max_abs_force': max_u,
        'snap_through_count': snaps.count,
        'x_final': truss.x.copy(),
    }
    assert tuple(metrics) == METRIC_KEYS
    return BatchResult(metrics, np.column_stack([truss.x, truss.v]), law.outputs.copy())


def scalar_reference(plant: PlantBatch, controller: ControllerBatch, i: int,
                     periods: float) -> Dict[str, float]:
    """Scenario ``i`` run by the scalar core: compute_metrics(closed_loop.simulate(...))."""
    cfg = controller.config(i)
    traj = simulate(plant.config(i), FuzzyFeedbackLinearization(cfg), periods)
    return compute_metrics(traj.x, traj.force, cfg.x_desired[0])


# ----------------------------------------------------------------- the uncontrolled truss


def _steps_per_period(plant: PlantBatch) -> int:
    """Plant steps per forcing period 2 pi/Omega (as truss_plant.chaos)."""
    return int(round(2.0 * plant.plant_rate_factor))


def poincare_batch(plant: PlantBatch, periods: int, transient_periods: int = 0,
                   progress: Optional[Progress] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Stroboscopic map of M uncontrolled trusses (chaos.poincare_section, vectorized).

    Returns (x, x'), each of shape (M, periods): the state at tau = 2 pi n / Omega for
    n = transient_periods + 1 .. transient_periods + periods (u = 0, RK4 with the excitation
    gamma sin(Omega tau) in the stages). The bifurcation diagram is x against the parameter
    that varies across the batch (gamma).
    """
    truss = _Truss(plant)
    spp, h = _steps_per_period(plant), truss.h
    xs = np.empty((len(plant), periods))
    vs = np.empty((len(plant), periods))
    k = 0
    total = transient_periods + periods
    for n in range(total):
        for _ in range(spp):
            truss.step(k * h, None)
            k += 1
        if n >= transient_periods:
            xs[:, n - transient_periods] = truss.x
            vs[:, n - transient_periods] = truss.v
        if progress is not None:
            progress(n + 1, total)
    return xs, vs


def _stiffness_and_force(x, th1, a2, a3, b):
    """(g(x), dg/dx) of model.restoring_force and model.restoring_force_stiffness, vectorized.

    dg/dx = sigma_bar/r + x (sigma_bar' x / r)/r - x sigma_bar x / r^3, with
    sigma_bar' = (theta - 1) - 3 alpha2 eps^2 + 5 alpha3 eps^4.
    """
    r = np.sqrt(x * x + b * b)
    eps = r - 1.0
    e2 = eps * eps
    sig = eps * (th1 + e2 * (-a2 + a3 * e2))
    g = x * sig / r
    dsig = th1 - 3.0 * a2 * eps * eps + 5.0 * a3 * eps ** 4
    return g, sig / r + x * (dsig * x / r) / r - x * sig * x / r ** 3


def largest_lyapunov_batch(plant: PlantBatch, periods: int, transient_periods: int = 10,
                           progress: Optional[Progress] = None) -> np.ndarray:
    """Largest Lyapunov exponent per unit tau of M uncontrolled trusses, shape (M,).

    Benettin's method as chaos.largest_lyapunov_exponent: ``transient_periods`` periods of
    RK4, then the truss with its variational equation dx' = dv, dv' = -xi dv - g'(x) dx by
    RK4, the tangent vector (dx, dv) starting at (1, 0) and renormalised once per forcing
    period; lambda_1 = sum(log |(dx, dv)|) / (periods 2 pi / Omega).
    """
    truss = _Truss(plant)
    spp, h = _steps_per_period(plant), truss.h
    k = 0
    total = transient_periods + periods
    for n in range(transient_periods):
        for _ in range(spp):
            truss.step(k * h, None)
            k += 1
        if progress is not None:
            progress(n + 1, total)
    gam, om, xi = plant.gamma, plant.omega, plant.xi
    th1, a2, a3, b = plant.theta - 1.0, plant.alpha2, plant.alpha3, plant.b
    neg_xi = -xi

    def f(t, x, v, dx, dv):
        g, stiff = _stiffness_and_force(x, th1, a2, a3, b)
        acc = gam * math.sin(om * t) - xi * v - g
        return v, acc, dv, neg_xi * dv - stiff * dx

    x, v = truss.x, truss.v
    dx = np.ones(len(plant))
    dv = np.zeros(len(plant))
    log_sum = np.zeros(len(plant))
    hh = 0.5 * h
    s = h / 6.0
    for n in range(periods):
        for _ in range(spp):
            tau = k * h
            a = f(tau, x, v, dx, dv)
            b_ = f(tau + hh, x + hh * a[0], v + hh * a[1], dx + hh * a[2], dv + hh * a[3])
            c = f(tau + hh, x + hh * b_[0], v + hh * b_[1], dx + hh * b_[2], dv + hh * b_[3])
            d = f(tau + h, x + h * c[0], v + h * c[1], dx + h * c[2], dv + h * c[3])
            x = x + s * (a[0] + 2.0 * b_[0] + 2.0 * c[0] + d[0])
            v = v + s * (a[1] + 2.0 * b_[1] + 2.0 * c[1] + d[1])
            dx = dx + s * (a[2] + 2.0 * b_[2] + 2.0 * c[2] + d[2])
            dv = dv + s * (a[3] + 2.0 * b_[3] + 2.0 * c[3] + d[3])
            k += 1
        norm = np.hypot(dx, dv)
        log_sum += np.log(norm)
        dx = dx / norm
        dv = dv / norm
        if progress is not None:
            progress(transient_periods + n + 1, total)
    return log_sum / (periods * spp * h)
