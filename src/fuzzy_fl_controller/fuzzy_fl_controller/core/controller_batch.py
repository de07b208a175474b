"""Batches of M controllers and the per-scenario results of the batch engine.

:class:`ControllerBatch` holds M controllers as arrays, checked against the controller's
parameter specifications as the node checks them; :class:`BatchResult` holds what
:func:`fuzzy_fl_controller.core.batch.simulate_batch` returns. The plants' counterpart is
:class:`truss_plant.core.batch.PlantBatch`. Nothing here imports rclpy.
"""

from dataclasses import dataclass, field, replace
import math
from typing import Any, Dict, Optional, Tuple

import numpy as np

from fuzzy_fl_controller.core.controller import ControllerConfig, controller_params, law_names
from fuzzy_fl_controller.core.laws import registry
from truss_plant.core.batch import batch_size, broadcast_column, check_values
from truss_runtime.params import DOUBLE, INTEGER, ParameterError


def _controller_specs() -> dict:
    """Return the controller's specs by name, ``lam`` for lambda (every registered law's)."""
    specs = {s.name: s for s in controller_params()}
    specs['lam'] = specs['lambda']
    return specs


@dataclass(frozen=True)
class ControllerBatch:
    """M controllers (field names as :class:`controller.ControllerConfig`).

    mode: shape (M,) integer index into :func:`controller.law_names` (the registered laws);
    lam (lambda), alpha2_hat, alpha3_hat, theta, b, xi (the estimates used in f_hat),
    adaptation_rate (vartheta), output_bound (D_max), force_limit (u_max): shape (M,);
    x_desired: (M, 2) = [x_d, x_d']; fuzzy_outputs: (M, N) rule outputs D_hat of mode
    'fuzzy'; law_values: every registered law's own parameters by ``LAW.PARAM``, the numbers
    as arrays of shape (M,), the others shared. Shared: omega, control_rate_factor and
    fuzzy_centers (C, N values).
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
    law_values: Dict[str, Any] = field(default_factory=dict)

    _PER_SCENARIO = ('lam', 'alpha2_hat', 'alpha3_hat', 'theta', 'b', 'xi', 'adaptation_rate',
                     'output_bound', 'force_limit')
    _ROWS = ('x_desired', 'fuzzy_outputs')

    @classmethod
    def from_config(cls, controller: ControllerConfig, size: Optional[int] = None,
                    **overrides) -> 'ControllerBatch':
        """Build a batch of copies of ``controller`` with per-scenario overrides.

        Parameters
        ----------
        controller : ControllerConfig
            The values every scenario takes where no override is given.
        size : int, optional
            Batch size M; by default the length of the array overrides (1 if none).
        **overrides
            mode (one name of ``law_names()`` or a sequence of names or of their indices), lam,
            alpha2_hat, alpha3_hat, theta, b, xi, adaptation_rate, output_bound, force_limit
            (scalars or arrays of shape (M,)), x_desired ((2,) or (M, 2)), fuzzy_outputs
            ((N,) or (M, N)) and a law's numeric parameters by ``LAW.PARAM`` (scalars or
            arrays of shape (M,); pass them as ``**{'smc.switching_gain': k}``). omega,
            control_rate_factor, fuzzy_centers and a law's non-numeric parameters are shared.

        Returns
        -------
        ControllerBatch
            Checked against the controller's parameter specifications, as the node checks.

        Raises
        ------
        ParameterError
            For a value out of range or an unknown mode.
        ValueError
            For an unknown or shared parameter, or arrays that do not broadcast to M.
        """
        numeric = numeric_law_params(controller)
        allowed = set(cls._PER_SCENARIO) | set(cls._ROWS) | {'mode'} | set(numeric)
        unknown = set(overrides) - allowed
        if unknown:
            raise ValueError(f'ControllerBatch: unknown or shared parameter(s) '
                             f'{sorted(unknown)}; per scenario: {sorted(allowed)}')
        m = batch_size(overrides, size, cls._ROWS)
        n_rules = len(controller.fuzzy_centers)
        cols = {k: broadcast_column(overrides.get(k, getattr(controller, k)), m, k)
                for k in cls._PER_SCENARIO}
        cols['x_desired'] = broadcast_column(overrides.get('x_desired', controller.x_desired),
                                             m, 'x_desired', 2)
        cols['fuzzy_outputs'] = broadcast_column(
            overrides.get('fuzzy_outputs', controller.fuzzy_outputs), m, 'fuzzy_outputs', n_rules)
        law_values = dict(controller.law_values)
        law_values.update({k: broadcast_column(overrides.get(k, controller.law_values[k]), m, k)
                           for k in numeric})
        batch = cls(mode=mode_codes(overrides.get('mode', controller.mode), m),
                    omega=controller.omega, control_rate_factor=controller.control_rate_factor,
                    fuzzy_centers=tuple(controller.fuzzy_centers), law_values=law_values,
                    **cols)
        batch.validate()
        return batch

    def validate(self) -> None:
        """Raise ParameterError/ValueError on out-of-range values or inconsistent shapes."""
        m = len(self)
        specs = _controller_specs()
        columns = {k: getattr(self, k) for k in self._PER_SCENARIO + self._ROWS}
        columns.update((k, v) for k, v in self.law_values.items() if isinstance(v, np.ndarray))
        for k, values in columns.items():
            check_values(specs[k], values, 'fuzzy_fl_controller')
            if len(values) != m:
                raise ValueError(f'ControllerBatch.{k} has {len(values)} rows, mode has {m}')
        if self.fuzzy_outputs.shape != (m, len(self.fuzzy_centers)):
            raise ParameterError('fuzzy_outputs', self.fuzzy_outputs.shape,
                                 f'one output per centre ({len(self.fuzzy_centers)} values)')
        if not np.all(np.diff(self.fuzzy_centers) > 0) or len(self.fuzzy_centers) < 2:
            raise ParameterError('fuzzy_centers', list(self.fuzzy_centers),
                                 specs['fuzzy_centers'].accepted())
        if self.mode.shape != (m,) or np.any((self.mode < 0) | (self.mode >= len(law_names()))):
            raise ValueError(f'ControllerBatch.mode must be {m} indices into {law_names()}')

    def __len__(self) -> int:
        return len(self.mode)

    @property
    def control_period(self) -> float:
        """T_c = pi / (control_rate_factor Omega), as ControllerConfig.control_period."""
        return math.pi / (self.control_rate_factor * self.omega)

    def take(self, index) -> 'ControllerBatch':
        """Return the scenarios ``index`` (slice, integer or boolean array) as a new batch."""
        per = {k: np.atleast_1d(getattr(self, k)[index])
               for k in self._PER_SCENARIO + ('mode',)}
        per.update({k: np.atleast_2d(getattr(self, k)[index]) for k in self._ROWS})
        per['law_values'] = {k: np.atleast_1d(v[index]) if isinstance(v, np.ndarray) else v
                             for k, v in self.law_values.items()}
        return replace(self, **per)

    def config(self, i: int) -> ControllerConfig:
        """Return scenario ``i`` as a scalar-core ControllerConfig."""
        integers = {s.name for s in registry.law_param_specs() if s.type == INTEGER}
        return ControllerConfig(
            mode=law_names()[int(self.mode[i])], omega=self.omega,
            control_rate_factor=self.control_rate_factor, fuzzy_centers=self.fuzzy_centers,
            x_desired=tuple(float(v) for v in self.x_desired[i]),
            fuzzy_outputs=tuple(float(v) for v in self.fuzzy_outputs[i]),
            law_values={k: _scalar(k, v, i, integers) for k, v in self.law_values.items()},
            **{k: float(getattr(self, k)[i]) for k in self._PER_SCENARIO})

    def law_column(self, name: str) -> np.ndarray:
        """Return the numeric law parameter ``LAW.PARAM`` of every scenario, shape (M,)."""
        return np.asarray(self.law_values[name], dtype=float)


def _scalar(name: str, value, i: int, integers) -> Any:
    """Return scenario ``i``'s value of law parameter ``name`` (an int for an integer one)."""
    if not isinstance(value, np.ndarray):
        return value
    return int(value[i]) if name in integers else float(value[i])


def numeric_law_params(controller: ControllerConfig) -> Dict[str, Any]:
    """Return the specs of the numeric law parameters (``LAW.PARAM``) of ``controller``."""
    return {s.name: s for s in registry.law_param_specs()
            if s.type in (DOUBLE, INTEGER) and s.name in controller.law_values}


def mode_codes(mode, size: int) -> np.ndarray:
    """Return mode name(s) or index(es) as an int8 array of shape (size,) into law_names()."""
    values = [mode] if isinstance(mode, (str, int, np.integer)) else list(mode)
    codes = []
    names = law_names()
    for v in values:
        if isinstance(v, str):
            registry.law_class(v)                     # an unknown name: the registered ones
            codes.append(names.index(v))
        else:
            codes.append(int(v))
    return np.array(np.broadcast_to(np.array(codes, dtype=np.int8), (size,)))


@dataclass
class BatchResult:
    """Per-scenario results of :func:`simulate_batch`.

    ``metrics``: the keys of ``metrics.METRIC_KEYS`` and ``metrics.DIVERGENCE_KEYS``, each
    an array of shape (M,) (snap_through_count as integers, diverged as booleans,
    diverged_tau NaN where the run did not diverge), and with ``theorem=True`` those of
    ``metrics.THEOREM_KEYS`` (theorem_holds as booleans). ``final_state``: (M, 2) state
    [x, x'] at the last sample N - 1. ``rule_outputs``: (M, N_rules) D_hat in use after the
    run (the adapted ones in modes 'adaptive' and 'fuzzy_smc', the configured ones in 'fuzzy',
    zeros in 'off', 'fl', 'smc' and 'pid').
    """

    metrics: Dict[str, np.ndarray]
    final_state: np.ndarray
    rule_outputs: np.ndarray

    def row(self, i: int) -> Dict[str, float]:
        """Return the metrics of scenario ``i`` as ``metrics.compute_metrics`` returns them.

        Integers for snap_through_count, booleans for diverged and theorem_holds, None for
        the diverged_tau of a run that did not diverge (NaN in the array), floats else.
        """
        def value(k, v):
            if k == 'snap_through_count':
                return int(v)
            if k in ('diverged', 'theorem_holds'):
                return bool(v)
            return None if k == 'diverged_tau' and math.isnan(v) else float(v)
        return {k: value(k, v[i]) for k, v in self.metrics.items()}
