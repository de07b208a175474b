"""M truss plants at once: the parameters of a batch as arrays of shape (M,).

The dynamics are not repeated here: :func:`truss_plant.core.integrator.rk4_step` and the functions
of :mod:`truss_plant.core.model` take a :class:`PlantBatch` where they take a TrussParams (its
fields are arrays), so every scenario of a batch reproduces the scalar plant to the last bit.
Nothing here imports rclpy.
"""

from dataclasses import dataclass, replace
import math
from typing import Optional, Sequence

import numpy as np

from truss_plant.core.divergence import BOUND_TEXT, within_bound
from truss_plant.core.model import PLANT_PARAMS, PlantConfig, TrussParams
from truss_runtime.params import ParameterError, ParamSpec

_PLANT_SPECS = {s.name: s for s in PLANT_PARAMS}


def check_values(spec: ParamSpec, values, owner: str) -> None:
    """Check the range of every element of ``values`` against ``spec``.

    Vectorized :meth:`ParamSpec.out_of_range`.

    Parameters
    ----------
    spec : ParamSpec
        The parameter's specification.
    values : array_like
        One value per scenario, shape (M,) or (M, n).
    owner : str
        Node or component named in the error.

    Raises
    ------
    ParameterError
        Naming the parameter, the first bad scenario and its value.
    """
    v = np.asarray(values, dtype=float)
    bad = spec.out_of_range(v)
    if bad.any():
        i = np.flatnonzero(bad.reshape(len(v), -1).any(axis=1))[0]
        raise ParameterError(spec.name, v[i].tolist(),
                             f'{spec.accepted()} ({owner}, scenario {i})')


def broadcast_column(value, size: int, name: str, width: Optional[int] = None) -> np.ndarray:
    """Return ``value`` broadcast to a fresh float array of shape (size,) or (size, width)."""
    shape = (size,) if width is None else (size, width)
    try:
        return np.array(np.broadcast_to(np.asarray(value, dtype=float), shape))
    except ValueError:
        raise ValueError(f'{name}: cannot broadcast shape {np.shape(value)} to {shape}') \
            from None


def batch_size(overrides: dict, size: Optional[int], per_row: Sequence[str]) -> int:
    """Return the batch size M: ``size``, else the length of the first array override."""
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
    """M truss plants (field names as :class:`truss_plant.core.model.PlantConfig`).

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
        """Build a batch of copies of ``plant`` with per-scenario overrides.

        Parameters
        ----------
        plant : PlantConfig
            The values every scenario takes where no override is given.
        size : int, optional
            Batch size M; by default the length of the array overrides (1 if none).
        **overrides
            theta, gamma, xi, b, alpha2, alpha3 (scalars or arrays of shape (M,)) and
            initial_state (shape (2,) or (M, 2)). omega and plant_rate_factor are shared.

        Returns
        -------
        PlantBatch
            Checked against the plant's parameter specifications.

        Raises
        ------
        ParameterError
            For a value out of range (naming the scenario).
        ValueError
            For an unknown or shared parameter, or arrays that do not broadcast to M.
        """
        unknown = set(overrides) - set(cls._PER_SCENARIO) - {'initial_state'}
        if unknown:
            raise ValueError(f'PlantBatch: unknown or shared parameter(s) {sorted(unknown)}; '
                             f'per scenario: {cls._PER_SCENARIO + ("initial_state",)}')
        m = batch_size(overrides, size, ('initial_state',))
        t = plant.truss
        cols = {k: broadcast_column(overrides.get(k, getattr(t, k)), m, k)
                for k in cls._PER_SCENARIO}
        cols['initial_state'] = broadcast_column(
            overrides.get('initial_state', plant.initial_state), m, 'initial_state', 2)
        batch = cls(omega=t.omega, plant_rate_factor=plant.plant_rate_factor, **cols)
        batch.validate()
        return batch

    def validate(self) -> None:
        """Raise ParameterError if any scenario has a value outside its accepted range."""
        for k in self._PER_SCENARIO + ('initial_state',):
            check_values(_PLANT_SPECS[k], getattr(self, k), 'truss_plant')
            if len(getattr(self, k)) != len(self):
                raise ValueError(f'PlantBatch.{k} has {len(getattr(self, k))} rows, '
                                 f'theta has {len(self)}')
        for k in ('omega', 'plant_rate_factor'):
            check_values(_PLANT_SPECS[k], np.array([getattr(self, k)]), 'truss_plant')
        outside = ~within_bound(self.initial_state[:, 0], self.initial_state[:, 1])
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise ParameterError('initial_state', self.initial_state[i].tolist(),
                                 f'within the divergence bound {BOUND_TEXT} '
                                 f'(truss_plant, scenario {i})')

    def __len__(self) -> int:
        return len(self.theta)

    @property
    def step_size(self) -> float:
        """RK4 step h = pi / (plant_rate_factor Omega), as PlantConfig.step_size."""
        return math.pi / (self.plant_rate_factor * self.omega)

    @property
    def steps_per_period(self) -> int:
        """Plant steps per forcing period 2 pi / Omega."""
        return int(round(2.0 * self.plant_rate_factor))

    def take(self, index) -> 'PlantBatch':
        """Return the scenarios ``index`` (slice, integer or boolean array) as a new batch."""
        per = {k: np.atleast_1d(getattr(self, k)[index]) for k in self._PER_SCENARIO}
        per['initial_state'] = np.atleast_2d(self.initial_state[index])
        return replace(self, **per)

    def config(self, i: int) -> PlantConfig:
        """Return scenario ``i`` as a scalar-core PlantConfig."""
        values = {k: float(getattr(self, k)[i]) for k in self._PER_SCENARIO}
        truss = TrussParams(omega=self.omega, **values)
        return PlantConfig(truss, tuple(float(v) for v in self.initial_state[i]),
                           self.plant_rate_factor)
