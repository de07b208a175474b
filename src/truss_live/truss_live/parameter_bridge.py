"""The live view's parameters: ROS nodes' parameters served to Foxglove clients.

The parameters of each node in ``parameter_nodes`` are the server's parameters, named
``<node>.<parameter>`` as foxglove_bridge names them (``/fuzzy_fl_controller.lambda``).
Getting and setting them calls the node's own ``rcl_interfaces`` parameter services through
rclpy's :class:`~rclpy.parameter_client.AsyncParameterClient`, as ``ros2 param get/set``
does, so a change is validated by the node itself; a refused change leaves the value as it
was and the node's reason goes to the clients as an error status
(``Setting parameter /fuzzy_fl_controller.lambda failed: <reason>``, the text of
``ros2 param set``). Changes made by anyone are pushed to the clients watching them
(``/parameter_events``). Unless the bridge allows parameter writes, every set is refused
(``Setting parameter /fuzzy_fl_controller.lambda failed: parameter writes from the live view
are off ...``) and never reaches the node; the values stay readable.
"""

import threading
from typing import Callable, Dict, List, Optional

import foxglove
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterEvent, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

PARAM_SEPARATOR = '.'          # <node>.<parameter>, as foxglove_bridge
WRITES_OFF = ('parameter writes from the live view are off (live_bridge parameter '
              'allow_parameter_writes; run_experiment --allow-parameter-writes)')


def ros_to_foxglove(name: str, value: ParameterMsg) -> foxglove.Parameter:
    """Return the foxglove Parameter of a ROS parameter value (doubles stay float64)."""
    native = parameter_value_to_python(value)
    if value.type == ParameterType.PARAMETER_DOUBLE:
        return foxglove.Parameter(name, value=float(native),
                                  type=foxglove.ParameterType.Float64)
    if value.type == ParameterType.PARAMETER_DOUBLE_ARRAY:
        return foxglove.Parameter(name, value=[float(v) for v in native],
                                  type=foxglove.ParameterType.Float64Array)
    if value.type == ParameterType.PARAMETER_BYTE_ARRAY:
        return foxglove.Parameter(name, value=bytes(native))
    if value.type == ParameterType.PARAMETER_NOT_SET:
        return foxglove.Parameter(name)
    return foxglove.Parameter(name, value=list(native) if isinstance(native, (list, tuple))
                              else native)


def foxglove_to_ros(name: str, value, current_type: int) -> ParameterMsg:
    """Return the ROS parameter a client's value means, given the parameter's current type.

    JSON has one number type: a whole number set on a double (array) parameter is a double, a
    whole float on an integer one an integer (as foxglove_bridge converts). Anything else is
    passed as it is, so the node itself accepts or refuses it with its reason.
    """
    if current_type == ParameterType.PARAMETER_DOUBLE and _is_number(value):
        value = float(value)
    elif current_type == ParameterType.PARAMETER_DOUBLE_ARRAY and isinstance(value, list) \
            and all(_is_number(v) for v in value):
        value = [float(v) for v in value]
    elif current_type == ParameterType.PARAMETER_INTEGER and isinstance(value, float) \
            and value.is_integer():
        value = int(value)
    if isinstance(value, list) and not value:
        kind = Parameter.Type(current_type) if current_type in (
            ParameterType.PARAMETER_BOOL_ARRAY, ParameterType.PARAMETER_INTEGER_ARRAY,
            ParameterType.PARAMETER_DOUBLE_ARRAY, ParameterType.PARAMETER_STRING_ARRAY) \
            else Parameter.Type.STRING_ARRAY
        return Parameter(name, kind, []).to_parameter_msg()
    return Parameter(name, value=value).to_parameter_msg()


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def split_name(full_name: str):
    """``/node.param`` -> (``/node``, ``param``); ValueError if it has no node part."""
    node, sep, param = full_name.partition(PARAM_SEPARATOR)
    if not sep or not node.startswith('/') or not param:
        raise ValueError(f"parameter name '{full_name}' is not <node>.<parameter>")
    return node, param


class ServiceError(RuntimeError):
    """A parameter service that is not there or did not answer in time."""


class NodeParameters:
    """The parameter services of one node, called from any thread.

    Each call waits at most ``timeout`` wall seconds for the services and again for the
    answer (the node's executor, spinning elsewhere, completes the requests).
    """

    def __init__(self, node: Node, target: str, timeout: float):
        self.target = target
        self.timeout = timeout
        self.client = AsyncParameterClient(node, target)

    def _call(self, send: Callable):
        if not self.client.wait_for_services(timeout_sec=self.timeout):
            raise ServiceError(f"the parameter services of node '{self.target}' are not "
                               f'available (waited {self.timeout:g} s)')
        done = threading.Event()
        future = send()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(self.timeout):
            future.cancel()
            raise ServiceError(f"the parameter services of node '{self.target}' did not "
                               f'answer within {self.timeout:g} s')
        return future.result()

    def names(self) -> List[str]:
        """Every parameter name of the node."""
        return list(self._call(self.client.list_parameters).result.names)

    def get(self, names: List[str]) -> Dict[str, ParameterMsg]:
        """Values of ``names`` (ParameterValue messages; NOT_SET for unknown ones)."""
        return dict(zip(names, self._call(lambda: self.client.get_parameters(names)).values))

    def set(self, parameters: List[ParameterMsg]):
        """SetParametersResult of each parameter, as ``ros2 param set`` gets them."""
        return self._call(lambda: self.client.set_parameters(parameters)).results


class ParameterBridge:
    """The parameters of the ``targets`` nodes for the Foxglove server's callbacks.

    ``counters`` (guarded by ``lock``) counts ``parameter_sets``, ``parameter_sets_refused``
    and ``parameter_requests_failed``; ``report(message)`` tells the clients of a failure (an
    error status) after it was logged. Without ``writes`` every set is refused.
    """

    def __init__(self, node: Node, targets: List[str], timeout: float, counters: dict,
                 lock: threading.Lock, report: Callable[[str], None], writes: bool = False):
        self.node = node
        self.writes = writes
        self.targets = {name: NodeParameters(node, name, timeout) for name in targets}
        self.counters = counters
        self.lock = lock
        self.report = report
        self.subscriptions = set()        # names the clients watch
        if self.targets:
            node.create_subscription(ParameterEvent, '/parameter_events',
                                     self._on_parameter_event, 10)
        self.push: Optional[Callable[[List[foxglove.Parameter]], None]] = None

    def _fail(self, message: str) -> None:
        with self.lock:
            self.counters['parameter_requests_failed'] += 1
        self.node.get_logger().warn(message)
        self.report(message)

    def get_parameters(self, full_names: List[str]) -> List[foxglove.Parameter]:
        """Return the current values of ``full_names`` (every node's parameters if empty)."""
        wanted: Dict[str, Optional[List[str]]] = {}
        for full_name in full_names:
            try:
                node, name = split_name(full_name)
            except ValueError as exc:
                self._fail(str(exc))
                continue
            if node in self.targets:
                wanted.setdefault(node, []).append(name)
        if not full_names:
            wanted = {node: None for node in self.targets}
        result = []
        for node, names in wanted.items():
            target = self.targets[node]
            try:
                values = target.get(names if names is not None else target.names())
            except ServiceError as exc:
                self._fail(f'Getting parameters of {node} failed: {exc}')
                continue
            result += [ros_to_foxglove(node + PARAM_SEPARATOR + name, value)
                       for name, value in values.items()
                       if value.type != ParameterType.PARAMETER_NOT_SET]
        return result

    def set_parameters(self, parameters: List[foxglove.Parameter]) -> List[foxglove.Parameter]:
        """Set each parameter on its node, as ``ros2 param set``; the values after the call.

        A refused value is reported with the node's reason and the current value returned;
        without ``writes``, every value is refused (:data:`WRITES_OFF`).
        """
        if not self.writes:
            for p in parameters:
                self._refuse(p.name, WRITES_OFF)
            return self.get_parameters([p.name for p in parameters])
        by_node: Dict[str, list] = {}
        for p in parameters:
            try:
                node, name = split_name(p.name)
            except ValueError as exc:
                self._fail(str(exc))
                continue
            if node not in self.targets:
                self._fail(f'Setting parameter {p.name} failed: node {node} is not one of '
                           f"parameter_nodes ({', '.join(self.targets)})")
                continue
            by_node.setdefault(node, []).append((name, p.get_value()))
        for node, items in by_node.items():
            target = self.targets[node]
            names = [name for name, _ in items]
            try:
                current = target.get(names)
                results = target.set([foxglove_to_ros(name, value, current[name].type)
                                      for name, value in items])
            except (ServiceError, TypeError, ValueError) as exc:
                self._fail(f'Setting parameters of {node} failed: {exc}')
                continue
            for name, result in zip(names, results):
                full_name = node + PARAM_SEPARATOR + name
                if result.successful:
                    with self.lock:
                        self.counters['parameter_sets'] += 1
                    self.node.get_logger().info(f'set {full_name}')
                else:
                    self._refuse(full_name, result.reason)
        return self.get_parameters([p.name for p in parameters])

    def _refuse(self, full_name: str, reason: str) -> None:
        """Count, log and report the refusal of a set of ``full_name``."""
        with self.lock:
            self.counters['parameter_sets'] += 1
            self.counters['parameter_sets_refused'] += 1
        message = f'Setting parameter {full_name} failed: {reason}'
        self.node.get_logger().warn(message)
        self.report(message)

    def watch(self, names: List[str]) -> None:
        """Clients watch ``names``: their changes are pushed."""
        with self.lock:
            self.subscriptions.update(names)
            self.node.status.update(watched=sorted(self.subscriptions))
        self.node.get_logger().info(f"clients watch {', '.join(names)}")

    def unwatch(self, names: List[str]) -> None:
        """No client watches ``names`` any more."""
        with self.lock:
            self.subscriptions.difference_update(names)

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        if event.node not in self.targets or self.push is None:
            return
        changed = [ros_to_foxglove(event.node + PARAM_SEPARATOR + p.name, p.value)
                   for p in list(event.new_parameters) + list(event.changed_parameters)]
        with self.lock:
            changed = [p for p in changed if p.name in self.subscriptions]
        if changed:
            self.push(changed)
