"""``live_bridge`` node: the running loop in Foxglove, through a Foxglove WebSocket server.

    ros2 run fuzzy_fl_controller live_bridge [--ros-args -p port:=8765]

then in Foxglove: *Open connection* -> *Foxglove WebSocket* -> ``ws://127.0.0.1:8765``.
Built on the Foxglove SDK (``foxglove-sdk``), since ``foxglove_bridge`` is C++ and not on PyPI.

Data: each of ``topics`` is advertised as a channel of that name once it has a publisher
(the graph is looked at every ``GRAPH_PERIOD``; the channel goes with its last publisher),
``cdr`` messages with their ``ros2msg`` schema (the definition text the recorder writes,
:mod:`mcap_format`), so Foxglove and PlotJuggler decode them as ROS 2 messages, live and
recorded alike. Messages are relayed
as the serialized bytes received, only to the clients that subscribed the channel (log time:
the receive time of the node's clock).

A slow client never slows the loop: the bridge subscribes best effort (a reliable publisher
never waits for it, not even in lockstep), and its callbacks only hand the bytes to the SDK,
which never blocks: each client has an outbox of ``client_backlog`` messages, and when a
client falls behind its oldest messages are dropped. Messages lost before the bridge (gaps in
a publisher's sequence numbers) are counted and published on ``/diagnostics`` with the
relayed counts; the SDK does not report the drops in a client's outbox.

Parameters: the parameters of the nodes in ``parameter_nodes`` are the server's parameters,
named ``<node>.<parameter>`` as foxglove_bridge names them (``/fuzzy_fl_controller.lambda``).
Getting and setting them calls the node's own ``rcl_interfaces`` parameter services, as
``ros2 param get/set`` does, so a change is validated by the node itself; a refused change
leaves the value as it was and the node's reason goes to the clients as an error status
(``Setting parameter /fuzzy_fl_controller.lambda failed: <reason>``, the text of
``ros2 param set``). Changes made by anyone are pushed to subscribed clients
(``/parameter_events``).
"""

import threading
from typing import Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray
import foxglove
from foxglove.websocket import Capability
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterEvent, ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from truss_recording import mcap_format
from truss_recording.recorder_node import MSG_CLASSES
from truss_runtime.params import DOUBLE, INTEGER, STRING, STRING_ARRAY, ParamSpec
from truss_runtime.diagnostics import CounterDiagnostics
from truss_runtime.spin import StartupError, spin_node
from truss_runtime.ros_params import declare_validated
from truss_runtime.status import STATUS_FILE, StatusFile
from truss_runtime.clocks import steady_clock
from truss_runtime.contract import DIAGNOSTICS_TOPIC

# what the bridge can relay: the recorder's topics and /diagnostics
LIVE_TOPIC_TYPES = {**mcap_format.TRUSS_TOPIC_TYPES,
                    DIAGNOSTICS_TOPIC: 'diagnostic_msgs/msg/DiagnosticArray'}
LIVE_MSG_CLASSES = {**MSG_CLASSES, 'diagnostic_msgs/msg/DiagnosticArray': DiagnosticArray}
# topics with one publisher by contract: a gap in its sequence numbers is a lost message
SINGLE_PUBLISHER_TOPICS = frozenset(mcap_format.TRUSS_TOPIC_TYPES)
PARAM_SEPARATOR = '.'          # <node>.<parameter>, as foxglove_bridge
CONTROLLER_NODE = '/fuzzy_fl_controller'

GRAPH_PERIOD = 0.5             # wall seconds between looks for topics that appeared or went
# best effort: a publisher never waits for the bridge; the depth covers a short stall
RELAY_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)

LIVE_BRIDGE_PARAMS = [
    ParamSpec('address', STRING, '127.0.0.1', 'Address the WebSocket server binds '
              '(0.0.0.0: every interface).', check=lambda a: len(a) > 0,
              check_text='non-empty', read_only=True),
    ParamSpec('port', INTEGER, 8765, 'TCP port of the WebSocket server (0: a free port, '
              'logged at start-up).', minimum=0, maximum=65535, read_only=True),
    ParamSpec('topics', STRING_ARRAY, list(LIVE_TOPIC_TYPES),
              'Topics to relay; any of ' + ', '.join(LIVE_TOPIC_TYPES) + '.',
              check=lambda t: len(t) > 0 and set(t) <= set(LIVE_TOPIC_TYPES),
              check_text='non-empty, each a truss topic or /diagnostics', read_only=True),
    ParamSpec('parameter_nodes', STRING_ARRAY, [CONTROLLER_NODE], 'Fully qualified names of '
              'the nodes whose parameters the clients get and set (empty: none).',
              check=lambda names: all(n.startswith('/') and PARAM_SEPARATOR not in n
                                      for n in names),
              check_text="each starting with '/', without '.'", read_only=True),
    ParamSpec('client_backlog', INTEGER, 1024, 'Messages buffered per client; when a client '
              'falls behind, its oldest are dropped (the loop never waits).',
              minimum=16, maximum=1 << 20, read_only=True),
    ParamSpec('parameter_timeout', DOUBLE, 2.0, "Wall seconds to wait for a node's "
              'parameter service before the request fails.', minimum=0.0,
              exclusive_minimum=True, read_only=True),
    STATUS_FILE,
]


def ros_to_foxglove(name: str, value: ParameterMsg) -> foxglove.Parameter:
    """A foxglove Parameter of a ROS parameter value: doubles keep their float64 type."""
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
    """The ROS parameter a client's value means, given the parameter's current type.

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
    """The ``rcl_interfaces`` parameter services of one node, called from any thread."""

    def __init__(self, node: Node, target: str, timeout: float):
        self.target = target
        self.timeout = timeout
        self.list_client = node.create_client(ListParameters, f'{target}/list_parameters')
        self.get_client = node.create_client(GetParameters, f'{target}/get_parameters')
        self.set_client = node.create_client(SetParameters, f'{target}/set_parameters')

    def _call(self, client, request):
        if not client.wait_for_service(timeout_sec=self.timeout):
            raise ServiceError(f"parameter service {client.srv_name} of node '{self.target}' "
                               f'is not available (waited {self.timeout:g} s)')
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        if not done.wait(self.timeout):
            client.remove_pending_request(future)
            raise ServiceError(f'{client.srv_name} did not answer within {self.timeout:g} s')
        return future.result()

    def names(self) -> List[str]:
        """Every parameter name of the node."""
        return list(self._call(self.list_client, ListParameters.Request()).result.names)

    def get(self, names: List[str]) -> Dict[str, ParameterMsg]:
        """Values of ``names`` (ParameterValue messages; NOT_SET for unknown ones)."""
        values = self._call(self.get_client, GetParameters.Request(names=names)).values
        return dict(zip(names, values))

    def set(self, parameters: List[ParameterMsg]):
        """SetParametersResult of each parameter, as ``ros2 param set`` gets them."""
        return self._call(self.set_client,
                          SetParameters.Request(parameters=parameters)).results


class _Listener(foxglove.websocket.ServerListener):
    """The SDK's callbacks (called on the server's threads), handed to the bridge."""

    def __init__(self, bridge: 'LiveBridgeNode'):
        self.bridge = bridge

    def on_subscribe(self, client, channel) -> None:
        self.bridge.on_subscribe(client, channel.topic)

    def on_unsubscribe(self, client, channel) -> None:
        self.bridge.on_unsubscribe(client, channel.topic)

    def on_get_parameters(self, client, param_names, request_id=None):
        return self.bridge.get_parameters(param_names)

    def on_set_parameters(self, client, parameters, request_id=None):
        return self.bridge.set_parameters(parameters)

    def on_parameters_subscribe(self, param_names) -> None:
        with self.bridge.lock:
            self.bridge.parameter_subscriptions.update(param_names)
            self.bridge.status.update(watched=sorted(self.bridge.parameter_subscriptions))
        self.bridge.get_logger().info(f"clients watch {', '.join(param_names)}")

    def on_parameters_unsubscribe(self, param_names) -> None:
        with self.bridge.lock:
            self.bridge.parameter_subscriptions.difference_update(param_names)


class LiveBridgeNode(Node):
    """Foxglove WebSocket server relaying the truss topics and serving the parameters."""

    def __init__(self):
        super().__init__('live_bridge')
        p = declare_validated(self, LIVE_BRIDGE_PARAMS)
        self.params = p
        self.status = StatusFile(p['status_file'], self.get_fully_qualified_name())
        self.lock = threading.Lock()      # counters, subscriptions: executor and server threads
        self.counters = {'clients_subscribed': 0, 'relayed': 0, 'lost_before_bridge': 0,
                         'parameter_sets': 0, 'parameter_sets_refused': 0,
                         'parameter_requests_failed': 0, 'client_backlog': p['client_backlog']}
        self.subscribers: Dict[str, set] = {}
        self.unsubscriptions: Dict[str, int] = {}      # per topic, since the start
        self.last_sequence: Dict[str, int] = {}
        self.parameter_subscriptions = set()
        self.targets = {name: NodeParameters(self, name, p['parameter_timeout'])
                        for name in p['parameter_nodes']}
        self.foxglove_context = foxglove.Context()
        self.channels: Dict[str, foxglove.Channel] = {}   # while the topic has a publisher
        self.names: Dict[str, str] = {}                    # topic: resolved name
        self.schemas: Dict[str, foxglove.Schema] = {}
        store = mcap_format.truss_typestore()
        for topic in p['topics']:
            msgtype = LIVE_TOPIC_TYPES[topic]
            subscription = self.create_subscription(
                LIVE_MSG_CLASSES[msgtype], topic,
                lambda data, info, t=topic: self._on_message(t, data, info), RELAY_QOS,
                raw=True)
            self.names[topic] = subscription.topic_name    # resolved, as the clients know it
            self.schemas[topic] = foxglove.Schema(
                name=msgtype, encoding='ros2msg',
                data=mcap_format.schema_text(store, msgtype).encode())
            self.subscribers[self.names[topic]] = set()
        if self.targets:
            self.create_subscription(ParameterEvent, '/parameter_events',
                                     self._on_parameter_event, 10)
        try:
            self.server = foxglove.start_server(
                name='truss-fuzzy-fl live_bridge', host=p['address'], port=p['port'],
                capabilities=[Capability.Parameters] if self.targets else [],
                server_listener=_Listener(self), supported_encodings=['cdr'],
                context=self.foxglove_context, message_backlog_size=p['client_backlog'])
        except Exception as exc:        # the SDK raises its own error type (e.g. port in use)
            raise StartupError(f"cannot serve on {p['address']}:{p['port']}: {exc}") from None
        self._advertise()
        self.create_timer(GRAPH_PERIOD, self._advertise,
                          clock=steady_clock())
        self.diagnostics = CounterDiagnostics(
            self, self.counters, ('lost_before_bridge', 'parameter_sets_refused',
                                  'parameter_requests_failed'), status=self.status)
        self.status.update(address=f"ws://{p['address']}:{self.server.port}",
                           relaying=list(self.names.values()), parameter_nodes=list(self.targets))
        self.get_logger().info(
            f"live view on ws://{p['address']}:{self.server.port} relaying "
            f"{', '.join(self.names.values())}; parameters of "
            f"{', '.join(self.targets) or 'no node'}")

    # -------------------------------------------------------------- data
    def _advertise(self) -> None:
        """Advertise each topic's channel while the topic has a publisher, as it appears."""
        for topic, name in self.names.items():
            present = self.count_publishers(name) > 0
            if present and topic not in self.channels:
                self._open(topic)
            elif not present and topic in self.channels:
                self.channels.pop(topic).close()
                self.get_logger().info(f'unadvertised {name}: no publisher')

    def _open(self, topic: str) -> foxglove.Channel:
        channel = foxglove.Channel(self.names[topic], message_encoding='cdr',
                                   schema=self.schemas[topic], context=self.foxglove_context)
        self.channels[topic] = channel
        self.get_logger().info(f'advertised {self.names[topic]}')
        return channel

    def _on_message(self, topic: str, data: bytes, info) -> None:
        if topic in SINGLE_PUBLISHER_TOPICS:
            sequence = info.get('publication_sequence_number', 0)
            last = self.last_sequence.get(topic)
            if last is not None and sequence > last + 1:
                self.counters['lost_before_bridge'] += sequence - last - 1
            self.last_sequence[topic] = sequence    # lower: a new publisher
        channel = self.channels.get(topic) or self._open(topic)   # before the graph showed it
        if channel.has_sinks():
            channel.log(data, log_time=self.get_clock().now().nanoseconds)
            self.counters['relayed'] += 1

    def on_subscribe(self, client, topic: str) -> None:
        """A client subscribed ``topic``."""
        with self.lock:
            self.subscribers.setdefault(topic, set()).add(client.id)
            self.counters['clients_subscribed'] = len(set().union(*self.subscribers.values()))
            self.status.update(subscribers={t: sorted(c) for t, c in self.subscribers.items()})
        self.get_logger().info(f'client {client.id} subscribed {topic}')

    def on_unsubscribe(self, client, topic: str) -> None:
        """A client unsubscribed ``topic`` (or left)."""
        with self.lock:
            self.subscribers.get(topic, set()).discard(client.id)
            self.counters['clients_subscribed'] = len(set().union(*self.subscribers.values()))
            self.unsubscriptions[topic] = self.unsubscriptions.get(topic, 0) + 1
            self.status.update(subscribers={t: sorted(c) for t, c in self.subscribers.items()},
                               unsubscriptions=dict(self.unsubscriptions))
        self.get_logger().info(f'client {client.id} unsubscribed {topic}')

    # -------------------------------------------------------------- parameters
    def _fail(self, message: str) -> None:
        with self.lock:
            self.counters['parameter_requests_failed'] += 1
        self.get_logger().warn(message)
        self.server.publish_status(message, foxglove.StatusLevel.Error)

    def get_parameters(self, full_names: List[str]) -> List[foxglove.Parameter]:
        """Current values of ``full_names`` (all parameters of every node if empty)."""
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

        A refused value is reported with the node's reason and the current value returned.
        """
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
                requests = [foxglove_to_ros(name, value, current[name].type)
                            for name, value in items]
                results = target.set(requests)
            except (ServiceError, TypeError, ValueError) as exc:
                self._fail(f'Setting parameters of {node} failed: {exc}')
                continue
            for name, result in zip(names, results):
                full_name = node + PARAM_SEPARATOR + name
                with self.lock:
                    self.counters['parameter_sets'] += 1
                    if not result.successful:
                        self.counters['parameter_sets_refused'] += 1
                if result.successful:
                    self.get_logger().info(f'set {full_name}')
                else:
                    message = f'Setting parameter {full_name} failed: {result.reason}'
                    self.get_logger().warn(message)
                    self.server.publish_status(message, foxglove.StatusLevel.Error)
        return self.get_parameters([p.name for p in parameters])

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        if event.node not in self.targets:
            return
        changed = [ros_to_foxglove(event.node + PARAM_SEPARATOR + p.name, p.value)
                   for p in list(event.new_parameters) + list(event.changed_parameters)]
        with self.lock:
            changed = [p for p in changed if p.name in self.parameter_subscriptions]
        if changed:
            self.server.publish_parameter_values(changed)

    def destroy_node(self) -> None:
        """Stop the server (clients are disconnected), log the counters, then destroy."""
        if getattr(self, 'server', None) is not None:
            self.server.stop()
        self.get_logger().info('shutting down; ' + ', '.join(
            f'{k} {v}' for k, v in self.counters.items()))
        self.status.update(counters=dict(self.counters), final=True)
        super().destroy_node()


def main(args=None) -> int:
    """Entry point of ``ros2 run fuzzy_fl_controller live_bridge``.

    On rclpy's SingleThreadedExecutor: the EventsExecutor of the other nodes fails on a
    subscription whose callback takes the MessageInfo (``SystemError: null argument to
    internal routine``, Jazzy 7.1.6), and the sequence numbers are how losses are counted.
    """
    return spin_node(LiveBridgeNode, 'live_bridge', args, executor_class=SingleThreadedExecutor)


if __name__ == '__main__':
    raise SystemExit(main())
