"""A node's counters (and its fault) on ``/diagnostics``."""

from typing import Callable, Optional, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from truss_runtime.clocks import steady_clock
from truss_runtime.contract import DIAGNOSTICS
from truss_runtime.status import StatusFile


class CounterDiagnostics:
    """Publish a node's counters on ``/diagnostics`` once per period of steady time.

    One DiagnosticStatus named after the node, a KeyValue per counter (and per entry of
    ``live()``, values read at each publication, e.g. the realtime publishers' drop counts,
    and the lifecycle state). The level is ERROR while ``fault`` is set (its reason is the
    message), else WARN while any of ``fault_keys`` is non-zero (bad input was counted), else
    OK. :meth:`publish` may be called at once when a fault happens. With ``status``, each
    publication also writes the values as the status file's ``counters``.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that publishes; its fully qualified name names the status.
    counters : dict
        The counters by name, read (not copied) at each publication.
    fault_keys : sequence of str
        Counters that put the level at WARN while non-zero.
    hardware_id : str
        The DiagnosticStatus's ``hardware_id``.
    period : float
        Seconds of steady time between publications.
    live : callable
        Returns more values (a dict) to publish with the counters.
    status : StatusFile, optional
        A status file that gets the values as ``counters`` at each publication.
    """

    def __init__(self, node: Node, counters: dict, fault_keys: Sequence[str],
                 hardware_id: str = '', period: float = 1.0,
                 live: Callable[[], dict] = dict, status: Optional[StatusFile] = None):
        self.node = node
        self.counters = counters
        self.fault_keys = tuple(fault_keys)
        self.hardware_id = hardware_id
        self.live = live
        self.status = status
        self.fault: Optional[str] = None
        self.publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS.name,
                                                DIAGNOSTICS.qos)
        node.create_timer(period, self.publish, clock=steady_clock())

    def publish(self) -> None:
        """Publish the counters now (and write them to the status file, if any)."""
        values = dict(self.counters)
        values.update(self.live())
        faults = {k: values.get(k, 0) for k in self.fault_keys if values.get(k, 0)}
        if self.fault is not None:
            level, message = DiagnosticStatus.ERROR, self.fault
        elif faults:
            level = DiagnosticStatus.WARN
            message = ', '.join(f'{k} {v}' for k, v in faults.items())
        else:
            level, message = DiagnosticStatus.OK, 'ok'
        status = DiagnosticStatus(
            level=level, name=self.node.get_fully_qualified_name(),
            hardware_id=self.hardware_id, message=message,
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(msg)
        if self.status is not None:
            self.status.update(counters=values)
