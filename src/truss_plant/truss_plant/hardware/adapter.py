"""The I/O boundary of a plant-side node: read the sensors, write the actuator (no rclpy).

:class:`TrussAdapter` is what a hardware driver implements; the node
(:mod:`truss_plant.plant_node`) does all the ROS work around it. :class:`SimulatedTruss` is
the adapter of the simulated plant: the core model (RK4, zero-order hold) plus, each set by
a parameter and off by default, what real hardware adds:

* sensor noise: zero-mean Gaussian with standard deviations ``sensor_noise`` = [sigma_x,
  sigma_x_dot] (seeded by ``noise_seed``, so runs repeat);
* quantization: readings rounded to multiples of ``sensor_resolution`` = [q_x, q_x_dot];
* measurement latency: a reading shows the state ``sensor_delay_steps`` plant steps old;
* actuator saturation: the applied force is clipped to |u| <= ``actuator_limit``;
* actuator lag: first order, du_a/dtau = (u_c - u_a)/T with T = ``actuator_time_constant``,
  discretised exactly per plant step (u_a held over each step).

With every imperfection off, SimulatedTruss is exactly the core's TrussSimulator.
"""

from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass
import math
import random
from typing import Deque, Optional, Tuple

from truss_plant.core.integrator import TrussSimulator
from truss_plant.core.model import PlantConfig
from truss_runtime.errors import HardwareError
from truss_runtime.params import DOUBLE, DOUBLE_ARRAY, INTEGER, ParamSpec, validate


class AdapterError(HardwareError):
    """The hardware failed (``open``, ``read`` or ``write``), with the reason.

    ros2_control's ``return_type::ERROR``: the node takes its fault path (safe force where the
    actuator can still be written, ``/diagnostics`` ERROR, lifecycle ``on_error``). The node
    treats any other exception from an adapter the same way; this one says the adapter knew.
    """


@dataclass(frozen=True)
class Measurement:
    """One sample as the plant side publishes it (the fields of truss_msgs/TrussState)."""

    x: float
    x_dot: float
    force: float      # actuator force applied over the step that ended at this sample


class TrussAdapter(ABC):
    """Sensor and actuator I/O of one truss, called by the node only.

    The node calls :meth:`open` when it is configured (connect to the device), then
    :meth:`read` once per plant step (period h in tau, ``step_size``) and
    :meth:`write` whenever a force is to be applied; the force holds until the next write.
    Both come from one thread (in realtime the node's stepping thread, which sets the rate),
    so an adapter needs no locking. A hardware adapter samples its sensors in ``read`` and
    must return promptly. A simulated adapter (``simulated = True``) advances its time by one
    step per read instead, which makes the lockstep time mode possible.
    """

    simulated = False
    # the adapter's own counters (e.g. packets lost), which the node puts on /diagnostics
    # beside its own; those named in fault_counters turn the status to WARN when non-zero
    counters: dict = {}
    fault_counters: tuple = ()

    def open(self) -> None:
        """Connect to the hardware; raise :class:`AdapterError` with the reason if it cannot."""

    @property
    @abstractmethod
    def step_size(self) -> float:
        """Plant step h in units of tau."""

    @abstractmethod
    def read(self) -> Measurement:
        """Return the sample of the next plant step (the first call: step 0)."""

    @abstractmethod
    def write(self, force: float) -> None:
        """Command the actuator force ``force`` (nondimensional u); held until the next call."""

    def close(self) -> None:
        """Release the hardware, leaving the actuator at zero force (callable more than once).

        ``read``/``write`` raise :class:`AdapterError` (or any exception): the success of
        every call is its return, as ros2_control's OK/ERROR.
        """
        self.write(0.0)


def _check_nonnegative(values) -> bool:
    return all(v >= 0.0 for v in values)


ADAPTER_PARAMS = [
    ParamSpec('sensor_noise', DOUBLE_ARRAY, [0.0, 0.0], 'Simulated adapter: standard '
              'deviations [sigma_x, sigma_x_dot] of zero-mean Gaussian sensor noise.',
              length=2, check=_check_nonnegative, check_text='non-negative', read_only=True),
    ParamSpec('noise_seed', INTEGER, 0, 'Simulated adapter: seed of the sensor noise.',
              minimum=0, read_only=True),
    ParamSpec('sensor_resolution', DOUBLE_ARRAY, [0.0, 0.0], 'Simulated adapter: '
              'quantization steps [q_x, q_x_dot] of the readings (0: none).', length=2,
              check=_check_nonnegative, check_text='non-negative', read_only=True),
    ParamSpec('sensor_delay_steps', INTEGER, 0, 'Simulated adapter: measurement latency in '
              'plant steps (a reading shows the state this many steps old).', minimum=0,
              maximum=100000, read_only=True),
    ParamSpec('actuator_limit', DOUBLE, 0.0, 'Simulated adapter: actuator saturation |u| <= '
              'actuator_limit (0: none).', minimum=0.0, read_only=True),
    ParamSpec('actuator_time_constant', DOUBLE, 0.0, 'Simulated adapter: first-order '
              'actuator lag T in units of tau (0: none).', minimum=0.0, read_only=True),
]


@dataclass(frozen=True)
class Imperfections:
    """Validated ADAPTER_PARAMS."""

    sensor_noise: Tuple[float, float] = (0.0, 0.0)
    noise_seed: int = 0
    sensor_resolution: Tuple[float, float] = (0.0, 0.0)
    sensor_delay_steps: int = 0
    actuator_limit: float = 0.0
    actuator_time_constant: float = 0.0

    @classmethod
    def from_dict(cls, values: dict) -> 'Imperfections':
        """From ADAPTER_PARAMS values (missing ones at their defaults); raise ParameterError."""
        v = validate(ADAPTER_PARAMS, values, owner='truss_plant')
        return cls(tuple(v['sensor_noise']), v['noise_seed'], tuple(v['sensor_resolution']),
                   v['sensor_delay_steps'], v['actuator_limit'], v['actuator_time_constant'])


def quantize(value: float, resolution: float) -> float:
    """``value`` rounded to the nearest multiple of ``resolution`` (unchanged if 0)."""
    return round(value / resolution) * resolution if resolution > 0.0 else value


class SimulatedTruss(TrussAdapter):
    """The core model behind the adapter interface, with optional hardware imperfections."""

    simulated = True

    def __init__(self, config: PlantConfig, imperfections: Optional[Imperfections] = None):
        self.sim = TrussSimulator(config)
        self.imperfections = imp = imperfections or Imperfections()
        self._rng = random.Random(imp.noise_seed)
        self._history: Deque[Tuple[float, float]] = deque(maxlen=imp.sensor_delay_steps + 1)
        self._commanded = 0.0
        self._lag_factor = (1.0 - math.exp(-self.sim.h / imp.actuator_time_constant)
                            if imp.actuator_time_constant > 0.0 else 1.0)
        self._started = False

    @property
    def step_size(self) -> float:
        return self.sim.h

    def write(self, force: float) -> None:
        self._commanded = float(force)

    def _actuator_force(self) -> float:
        """Force over the coming step: saturation, then the lag from the force held so far."""
        imp = self.imperfections
        u = self._commanded
        if imp.actuator_limit > 0.0:
            u = min(max(u, -imp.actuator_limit), imp.actuator_limit)
        if self._lag_factor == 1.0:
            return u
        return self.sim.force + self._lag_factor * (u - self.sim.force)

    def read(self) -> Measurement:
        sim = self.sim
        if self._started:
            sim.apply_force(self._actuator_force())
            sim.step()
        else:
            self._started = True
        self._history.append((sim.x, sim.x_dot))
        x, x_dot = self._history[0]
        imp = self.imperfections
        if imp.sensor_noise[0] > 0.0:
            x += self._rng.gauss(0.0, imp.sensor_noise[0])
        if imp.sensor_noise[1] > 0.0:
            x_dot += self._rng.gauss(0.0, imp.sensor_noise[1])
        x = quantize(x, imp.sensor_resolution[0])
        x_dot = quantize(x_dot, imp.sensor_resolution[1])
        return Measurement(x, x_dot, sim.last_step_force)
