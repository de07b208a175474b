r"""``driver_node``: the template of a hardware driver for the truss (node name ``truss_plant``).

Same topics, messages, QoS, parameters and behaviour as ``plant_node`` (the node is
:class:`truss_plant.plant_node.TrussPlantNode`, where all the ROS work lives); only the
adapter differs. Here it is :class:`truss_plant.hardware.adapter.SimulatedTruss` with the hardware
imperfections of ``ADAPTER_PARAMS`` (sensor noise, quantization, measurement latency,
actuator saturation and lag), so the controller can be tried against sensing and actuation
as real hardware brings them; with ``adapter:=udp`` it is
:class:`truss_plant.hardware.udp.UdpTruss`, a real transport to the rig emulator
``truss_device`` (parameters ``UDP_PARAMS``)::

    ros2 run truss_plant driver_node --ros-args --params-file config/paper.yaml \
        -p sensor_noise:="[0.002, 0.005]" -p actuator_time_constant:=0.05

To drive a real truss:

1. subclass :class:`truss_plant.hardware.adapter.TrussAdapter`: ``read()`` samples the sensors and
   returns a ``Measurement`` (x = X/L0, dx/dtau and the actuator force applied, all
   nondimensional), ``write(force)`` commands the actuator, ``open()`` connects (called at
   configure), ``close()`` leaves it at zero force (cleanup, shutdown, on_error),
   ``step_size`` is the sample period h in tau. A failure is an exception (``AdapterError``
   or any other): the node takes its fault path (docs/interface.md, Faults). ``read`` and
   ``write`` are called from the node's stepping thread alone (SCHED_FIFO at
   ``thread_priority`` where allowed), so they need no locking, and each must return well
   within one period h · ``seconds_per_tau``;
2. declare its parameters as ``ParamSpec`` entries (validated at start-up and listed in
   docs/parameters.md like all others) and return the adapter from ``make_adapter``;
3. run it with ``time_mode: realtime`` (lockstep needs a simulated adapter) and check it with
   ``scripts/check_plant`` before the controller is connected (docs/interface.md).
"""

from truss_plant.core.model import PLANT_PARAMS, PlantConfig
from truss_plant.hardware.adapter import (
    ADAPTER_PARAMS,
    Imperfections,
    SimulatedTruss,
    TrussAdapter,
)
from truss_plant.hardware.udp import UdpTruss
from truss_plant.parameters import DRIVER_ADAPTER_PARAMS
from truss_plant.plant_node import TrussPlantNode
from truss_runtime.params import pick
from truss_runtime.spin import spin_node


def make_adapter(params: dict) -> TrussAdapter:
    """Build the adapter of this driver from its validated parameters (replace for hardware).

    ``adapter`` 'simulated' gives a SimulatedTruss with the imperfections of
    ``ADAPTER_PARAMS``, 'udp' a UdpTruss connected to ``truss_device``.
    """
    config = PlantConfig.from_dict(pick(PLANT_PARAMS, params))
    if params['adapter'] == 'simulated':
        return SimulatedTruss(config, Imperfections.from_dict(pick(ADAPTER_PARAMS, params)))
    return UdpTruss.from_params(config.step_size, params['seconds_per_tau'], params)


def make_node() -> TrussPlantNode:
    """Return the driver node: the plant node around this driver's adapter and parameters."""
    return TrussPlantNode(make_adapter, DRIVER_ADAPTER_PARAMS)  # declares DRIVER_NODE_PARAMS


def main(args=None) -> int:
    """Entry point of ``ros2 run truss_plant driver_node``."""
    return spin_node(make_node, 'truss_plant', args)


if __name__ == '__main__':
    raise SystemExit(main())
