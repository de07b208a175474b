"""``live_bridge`` node: the running loop in Foxglove, through a Foxglove WebSocket server.

    ros2 run truss_live live_bridge [--ros-args -p port:=8765 -r __ns:=/rig_a]

then in Foxglove: *Open connection* -> *Foxglove WebSocket* -> ``ws://127.0.0.1:8765``.
Built on the Foxglove SDK (``foxglove-sdk``), since ``foxglove_bridge`` is C++ and not on PyPI.

Data: each of ``topics`` (by default the contract's topics of the bridge's namespace,
``/clock`` and ``/diagnostics``) is advertised as a channel of that name once it has a publisher
(the graph is looked at every ``GRAPH_PERIOD``; the channel goes with its last publisher),
``cdr`` messages with their ``ros2msg`` schema (the definition text the recorder writes,
:mod:`mcap_format`), so Foxglove and PlotJuggler decode them as ROS 2 messages, live and
recorded alike. Messages are relayed as the serialized bytes received, only to the clients
that subscribed the channel (log time: the receive time of the node's clock).

A slow client never slows the loop: the bridge subscribes best effort (a reliable publisher
never waits for it, not even in lockstep), and its callbacks only hand the bytes to the SDK,
which never blocks: each client has an outbox of ``client_backlog`` messages, and when a
client falls behind its oldest messages are dropped. Messages lost before the bridge (gaps in
a publisher's sequence numbers) are counted and published on ``/diagnostics`` with the
relayed counts, and so is what the SDK logs of the clients (:mod:`truss_live.sdk_log`): the
connections, those it closed for a protocol error, the handshakes it refused and its reports
of a full outbox (it gives no count of the dropped messages); the messages it refuses are
answered with an error status but not counted (they are logged under a lock, see there). A
client's subscriptions cost a dictionary update; the status file and the log get
them once per ``GRAPH_PERIOD``, so a storm of subscriptions does not hold up the relay.

Access (:mod:`truss_live.access`, docs/security.md): the server binds a loopback address
unless ``allow_remote``, and then logs who can reach it. The parameters of the nodes in
``parameter_nodes`` (relative names in the bridge's namespace) are the server's parameters,
served by :class:`truss_live.parameter_bridge.ParameterBridge`: clients read them, and set
them only with ``allow_parameter_writes``. The SDK gives no hook into the handshake, so the
server cannot refuse a browser's page by its ``Origin``.
"""

import threading
from typing import Dict

import foxglove
from foxglove.websocket import Capability
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from truss_live import access, sdk_log
from truss_live.parameter_bridge import PARAM_SEPARATOR, ParameterBridge
from truss_recording import mcap_format
from truss_runtime.clocks import steady_clock
from truss_runtime.contract import RECORDED_TOPICS, RELAY_QOS, TOPICS, find_topic, resolve
from truss_runtime.diagnostics import CounterDiagnostics
from truss_runtime.params import DOUBLE, INTEGER, STRING_ARRAY, ParamSpec
from truss_runtime.ros_params import declare_validated
from truss_runtime.spin import StartupError, spin_node
from truss_runtime.status import STATUS_FILE, StatusFile

GRAPH_PERIOD = 0.5             # wall seconds between looks for topics that appeared or went
STOP_WAIT = 2.0                # wall seconds the server may take to stop
# the counters that put the bridge's /diagnostics at WARN while non-zero
WARN_COUNTERS = ('lost_before_bridge', 'parameter_sets_refused', 'parameter_requests_failed',
                 'client_protocol_errors', 'handshakes_refused', sdk_log.DROPS_KEY)


def stop_server(server, wait: float = STOP_WAIT) -> threading.Thread:
    """Stop a Foxglove server, waiting at most ``wait`` wall seconds.

    ``WebSocketServer.stop`` waits until each client was sent its close frame, which for a
    client that stopped reading, once the socket's buffers are full, takes minutes; it waits
    without the GIL, so it is left to finish in a daemon thread, which the process's exit
    ends. Returns that thread: alive if the server has not stopped yet (``stop`` must not be
    called again meanwhile: the SDK refuses a second call while the first runs).
    """
    stopper = threading.Thread(target=server.stop, name='foxglove-stop', daemon=True)
    stopper.start()
    stopper.join(wait)
    return stopper


def live_topic(name: str, namespace: str = '/'):
    """Return the contract topic of a relayable name resolved in ``namespace``, or None.

    Relayable: a truss topic, /clock or /diagnostics.
    """
    found = find_topic(resolve(name, namespace))
    return found[0] if found is not None else None


LIVE_BRIDGE_PARAMS = [
    *access.ACCESS_PARAMS,
    ParamSpec('port', INTEGER, 8765, 'TCP port of the WebSocket server (0: a free port, '
              'logged at start-up).', minimum=0, maximum=65535, read_only=True),
    ParamSpec('topics', STRING_ARRAY, [t.name for t in TOPICS],
              "Topics to relay, relative ones in the bridge's namespace; any of "
              + ', '.join(t.name for t in TOPICS) + ', or a truss topic of another namespace.',
              check=lambda t: len(t) > 0 and all(live_topic(name) for name in t),
              check_text='non-empty, each a truss topic, /clock or /diagnostics',
              read_only=True),
    ParamSpec('parameter_nodes', STRING_ARRAY, ['fuzzy_fl_controller'], 'Names of the nodes '
              "whose parameters the clients get and set, relative ones in the bridge's "
              'namespace (empty: none).',
              check=lambda names: all(n.strip('/') and PARAM_SEPARATOR not in n
                                      for n in names),
              check_text="each a node name, without '.'", read_only=True),
    ParamSpec('client_backlog', INTEGER, 1024, 'Messages buffered per client; when a client '
              'falls behind, its oldest are dropped (the loop never waits).',
              minimum=16, maximum=1 << 20, read_only=True),
    ParamSpec('parameter_timeout', DOUBLE, 2.0, "Wall seconds to wait for a node's "
              'parameter service before the request fails.', minimum=0.0,
              exclusive_minimum=True, read_only=True),
    STATUS_FILE,
]


class _Listener(foxglove.websocket.ServerListener):
    """The SDK's callbacks (called on the server's threads), handed to the bridge."""

    def __init__(self, bridge: 'LiveBridgeNode'):
        self.bridge = bridge

    def on_subscribe(self, client, channel) -> None:
        self.bridge.on_subscribe(client, channel.topic)

    def on_unsubscribe(self, client, channel) -> None:
        self.bridge.on_unsubscribe(client, channel.topic)

    def on_get_parameters(self, client, param_names, request_id=None):
        return self.bridge.parameters.get_parameters(param_names)

    def on_set_parameters(self, client, parameters, request_id=None):
        return self.bridge.parameters.set_parameters(parameters)

    def on_parameters_subscribe(self, param_names) -> None:
        self.bridge.parameters.watch(param_names)

    def on_parameters_unsubscribe(self, param_names) -> None:
        self.bridge.parameters.unwatch(param_names)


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
        self.subscriptions_changed = False             # not yet in the status file and log
        self.last_sequence: Dict[str, int] = {}
        try:
            access.check_bind(p['address'], p['allow_remote'])
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        logger = self.get_logger()
        sdk_log.install(sdk_log.SdkLogCounter(
            self.counters, self.lock,
            lambda warn, text: logger.warn(text) if warn else logger.info(text)))
        self.parameters = ParameterBridge(
            self, [resolve(n, self.get_namespace()) for n in p['parameter_nodes']],
            p['parameter_timeout'], self.counters, self.lock,
            lambda message: self.server.publish_status(message, foxglove.StatusLevel.Error),
            writes=p['allow_parameter_writes'])
        self.foxglove_context = foxglove.Context()
        self.channels: Dict[str, foxglove.Channel] = {}   # while the topic has a publisher
        self.names = []                                    # resolved names, as configured
        self.schemas: Dict[str, foxglove.Schema] = {}
        self.single_publisher = set()   # one publisher by contract: a sequence gap is a loss
        store = mcap_format.truss_typestore()
        for name in p['topics']:
            topic, resolved = live_topic(name), self.resolve_topic_name(name)
            self.create_subscription(
                topic.msg_class(), resolved,
                lambda data, info, t=resolved: self._on_message(t, data, info), RELAY_QOS,
                raw=True)
            self.names.append(resolved)
            self.schemas[resolved] = foxglove.Schema(
                name=topic.type_name, encoding='ros2msg',
                data=mcap_format.schema_text(store, topic.type_name).encode())
            self.subscribers[resolved] = set()
            if topic in RECORDED_TOPICS:
                self.single_publisher.add(resolved)
        targets = self.parameters.targets
        try:
            self.server = foxglove.start_server(
                name='truss-fuzzy-fl live_bridge', host=p['address'], port=p['port'],
                capabilities=[Capability.Parameters] if targets else [],
                server_listener=_Listener(self), supported_encodings=['cdr'],
                context=self.foxglove_context, message_backlog_size=p['client_backlog'])
        except Exception as exc:        # the SDK raises its own error type (e.g. port in use)
            raise StartupError(f"cannot serve on {p['address']}:{p['port']}: {exc}") from None
        self.parameters.push = self.server.publish_parameter_values
        self._advertise()
        self.create_timer(GRAPH_PERIOD, self._on_graph_period, clock=steady_clock())
        self.diagnostics = CounterDiagnostics(self, self.counters, WARN_COUNTERS,
                                              status=self.status)
        self.status.update(address=f"ws://{p['address']}:{self.server.port}",
                           relaying=list(self.names), parameter_nodes=list(targets),
                           parameter_writes=p['allow_parameter_writes'])
        writes = 'read and set' if p['allow_parameter_writes'] else 'read only'
        self.get_logger().info(
            f"live view on ws://{p['address']}:{self.server.port} relaying "
            f"{', '.join(self.names)}; parameters ({writes}) of "
            f"{', '.join(targets) or 'no node'}")
        remote = not access.is_loopback(p['address'])
        who = access.reach(p['address'], self.server.port, p['allow_parameter_writes'],
                           list(targets), access.interface_addresses() if remote else ())
        if remote or p['allow_parameter_writes']:
            self.get_logger().warn(who)
        else:
            self.get_logger().info(who)

    def _on_graph_period(self) -> None:
        self._advertise()
        self._write_subscriptions()

    def _advertise(self) -> None:
        """Advertise each topic's channel while the topic has a publisher, as it appears."""
        for name in self.names:
            present = self.count_publishers(name) > 0
            if present and name not in self.channels:
                self._open(name)
            elif not present and name in self.channels:
                self.channels.pop(name).close()
                self.get_logger().info(f'unadvertised {name}: no publisher')

    def _open(self, name: str) -> foxglove.Channel:
        channel = foxglove.Channel(name, message_encoding='cdr', schema=self.schemas[name],
                                   context=self.foxglove_context)
        self.channels[name] = channel
        self.get_logger().info(f'advertised {name}')
        return channel

    def _on_message(self, name: str, data: bytes, info) -> None:
        if name in self.single_publisher:
            sequence = info.get('publication_sequence_number', 0)
            last = self.last_sequence.get(name)
            if last is not None and sequence > last + 1:
                self.counters['lost_before_bridge'] += sequence - last - 1
            self.last_sequence[name] = sequence    # lower: a new publisher
        channel = self.channels.get(name) or self._open(name)   # before the graph showed it
        if channel.has_sinks():
            channel.log(data, log_time=self.get_clock().now().nanoseconds)
            self.counters['relayed'] += 1

    def on_subscribe(self, client, topic: str) -> None:
        """Count a client's subscription of ``topic`` (in the status file within a period)."""
        with self.lock:
            self.subscribers.setdefault(topic, set()).add(client.id)
            self.counters['clients_subscribed'] = len(set().union(*self.subscribers.values()))
            self.subscriptions_changed = True

    def on_unsubscribe(self, client, topic: str) -> None:
        """Count a client's end of its subscription of ``topic`` (or the client left)."""
        with self.lock:
            self.subscribers.get(topic, set()).discard(client.id)
            self.counters['clients_subscribed'] = len(set().union(*self.subscribers.values()))
            self.unsubscriptions[topic] = self.unsubscriptions.get(topic, 0) + 1
            self.subscriptions_changed = True

    def _write_subscriptions(self) -> None:
        """Write the subscriptions to the status file and the log, if they changed."""
        with self.lock:
            if not self.subscriptions_changed:
                return
            self.subscriptions_changed = False
            subscribers = {t: sorted(c) for t, c in self.subscribers.items()}
            self.status.update(subscribers=subscribers,
                               unsubscriptions=dict(self.unsubscriptions))
        held = [f"{t} by clients {', '.join(map(str, c))}" for t, c in subscribers.items() if c]
        self.get_logger().info(f"subscriptions: {'; '.join(held) or 'none'}")

    def destroy_node(self) -> None:
        """Stop the server (clients are disconnected), log the counters, then destroy."""
        if getattr(self, 'server', None) is not None:
            if stop_server(self.server).is_alive():
                self.get_logger().warn(
                    f'the WebSocket server did not stop within {STOP_WAIT:g} s (a client '
                    'that stopped reading); the process ends without waiting for it')
            self._write_subscriptions()
        self.get_logger().info('shutting down; ' + ', '.join(
            f'{k} {v}' for k, v in self.counters.items()))
        self.status.update(counters=dict(self.counters), final=True)
        super().destroy_node()


def main(args=None) -> int:
    """Entry point of ``ros2 run truss_live live_bridge``.

    On rclpy's SingleThreadedExecutor: the EventsExecutor of the other nodes fails on a
    subscription whose callback takes the MessageInfo (``SystemError: null argument to
    internal routine``, Jazzy 7.1.6), and the sequence numbers are how losses are counted.
    """
    return spin_node(LiveBridgeNode, 'live_bridge', args, executor_class=SingleThreadedExecutor)


if __name__ == '__main__':
    raise SystemExit(main())
