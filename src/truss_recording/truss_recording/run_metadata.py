"""The run metadata of a recording the runner did not describe: read from the running nodes.

A recorder started by hand (no ``run_parameters_file``) reads the parameters of the plant and
the controller of its namespace with rclpy's parameter client, so that its recording carries
what the runner's carries: metadata ``run_parameters`` (a ROS 2 parameter file, one entry per
node, ``truss_plant`` and ``fuzzy_fl_controller``) and ``run`` (``time_mode``,
``git_revision``). The nodes are the ones the topic contract names: the publisher of the
namespace's state topic (the plant or a driver) and the publisher of its commands (the
controller).
"""

import time
from typing import Dict, List, Optional

from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from truss_runtime import param_files
from truss_runtime.contract import COMMAND, STATE
from truss_runtime.provenance import git_revision
from truss_runtime.ros_params import is_ros_own

REQUEST_TIMEOUT = 5.0      # wall seconds a parameter request may take before it is sent again


class _NodeParameterRead:
    """Lists and gets every parameter of one node (ROS's own ones left out), polled."""

    def __init__(self, node: Node, name: str, namespace: str):
        self.name = name
        self.fully_qualified_name = namespace.rstrip('/') + '/' + name
        self.client = AsyncParameterClient(node, self.fully_qualified_name)
        self.future = None
        self.sent_at = 0.0
        self.names: Optional[List[str]] = None
        self.values: Optional[Dict[str, object]] = None

    def poll(self) -> bool:
        """Advance the read; True once the values are known."""
        if self.values is not None:
            return True
        if self.future is None:
            if self.client.services_are_ready():
                self._send()
            return False
        if not self.future.done():
            if time.monotonic() - self.sent_at > REQUEST_TIMEOUT:
                self.future.cancel()
                self.future = None             # lost: asked again at the next poll
            return False
        response, self.future = self.future.result(), None
        if self.names is None:
            self.names = sorted(n for n in response.result.names if not is_ros_own(n))
            self._send()
        else:
            self.values = {name: _python_value(value)
                           for name, value in zip(self.names, response.values)
                           if value.type != ParameterType.PARAMETER_NOT_SET}
        return self.values is not None

    def _send(self) -> None:
        self.future = (self.client.list_parameters() if self.names is None
                       else self.client.get_parameters(self.names))
        self.sent_at = time.monotonic()


def _python_value(value):
    """Return a ParameterValue as the plain Python value a parameter file holds."""
    native = parameter_value_to_python(value)
    return list(native) if isinstance(native, (list, tuple)) else native


class RunParameterReader:
    """Reads the parameters of the plant and the controller running in ``namespace``.

    :meth:`poll` (from a steady timer of ``node``) finds the publishers of the namespace's
    state and command topics in the graph, waits for their parameter services and reads
    every parameter they declared; :attr:`done` is then True and :meth:`run_parameters` /
    :meth:`run` give the metadata.
    """

    def __init__(self, node: Node, namespace: str):
        self.node = node
        self.namespace = namespace
        self.topics = (STATE.resolve(namespace), COMMAND.resolve(namespace))
        self.reads: Dict[str, _NodeParameterRead] = {}     # topic: read of its publisher
        self.done = False

    def poll(self) -> bool:
        """Advance every read; True once both nodes' parameters are known."""
        if self.done:
            return True
        for topic in self.topics:
            if topic not in self.reads:
                name = self._publisher_name(topic)
                if name is not None:
                    same = [r for r in self.reads.values() if r.name == name]
                    self.reads[topic] = same[0] if same else _NodeParameterRead(
                        self.node, name, self.namespace)
        self.done = self.all_found and all([read.poll() for read in set(self.reads.values())])
        return self.done

    @property
    def all_found(self) -> bool:
        """Whether the plant and the controller were both found (their reads under way)."""
        return len(self.reads) == len(self.topics)

    def _publisher_name(self, topic: str) -> Optional[str]:
        names = sorted({i.node_name for i in self.node.get_publishers_info_by_topic(topic)
                        if i.node_namespace == self.namespace
                        and not i.node_name.startswith('_NODE_NAME_UNKNOWN')})
        return names[0] if names else None

    def nodes(self) -> List[str]:
        """Fully qualified names of the nodes found so far (plant first)."""
        return list(dict.fromkeys(self.reads[t].fully_qualified_name for t in self.topics
                                  if t in self.reads))

    def run_parameters(self) -> str:
        """Return the ROS 2 parameter file of the nodes' values (plant first; when done)."""
        by_node = {}
        for topic in self.topics:
            read = self.reads[topic]
            by_node[read.name] = read.values
        return param_files.to_parameter_yaml(by_node)

    def run(self) -> Dict[str, str]:
        """Metadata 'run': the time mode (the plant's, when known) and the git revision."""
        info = {}
        for topic in self.topics:
            read = self.reads.get(topic)
            if read is not None and read.values and 'time_mode' in read.values:
                info['time_mode'] = str(read.values['time_mode'])
                break
        info['git_revision'] = git_revision()
        return info
