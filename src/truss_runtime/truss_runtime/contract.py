"""The topic contract between plant, controller, recorder and tools.

Names, types, QoS, stamps, the acknowledgment wait, and the publisher that survives a slow
subscriber.

Each topic is one :class:`Topic`. Its name is relative (as in ros2/demos), so
``--ros-args -r __ns:=/rig_a`` moves a plant-controller pair to ``/rig_a/truss/...``; in the
default namespace they are ``/truss/...``. ``/clock`` and ``/diagnostics`` stay absolute, as
the ROS conventions want. :func:`resolve` builds a resolved name, :func:`find_topic` tells the
contract topic and namespace of one.

Every QoS profile of the project is defined here, and why (see the README's topic contract):

* ``truss/state``, ``truss/force_command``, ``truss/controller_status``: RELIABLE,
  KEEP_ALL, VOLATILE (``LOOP_QOS``): in lockstep a lost sample stalls the handshake and a
  recorder must see every step; :class:`FlowControlledPublisher` turns a full history into
  backpressure (lockstep) or a counted drop (realtime). Volatile: a late joiner must never
  act on an old state or force.
* the controller's state subscription: RELIABLE, KEEP_LAST 1 (``LATEST_QOS``).
* ``/clock``: RELIABLE, KEEP_LAST 1 (``CLOCK_QOS``); only the newest time matters.
* ``/diagnostics``: KEEP_LAST 10 (``DIAGNOSTICS_QOS``), as diagnostic_aggregator and rqt
  expect.
* readers that must never slow a publisher down, best effort: the live view's relay
  (``RELAY_QOS``, depth 100: a short stall) and the plant check's reader of a plant that
  only offers best effort (``MONITOR_QOS``, depth 1000).
"""

from dataclasses import dataclass, field
import importlib
import math
import time
from typing import Iterable, Optional, Tuple, Union

from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

LOOP_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
RELAY_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
MONITOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)


def message_class(type_name: str):
    """Return the installed Python class of a ROS message type.

    Parameters
    ----------
    type_name
        The ROS type name, ``package/msg/Name`` (``truss_msgs/msg/TrussState``).

    Returns
    -------
    type
        The message class, imported on this call.

    Raises
    ------
    ImportError
        When the package is not installed.
    AttributeError
        When the package has no such type.
    """
    package, _, name = type_name.replace('/msg/', '/').partition('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


@dataclass(frozen=True)
class Topic:
    """One topic of the contract.

    ``name`` is relative to the node's namespace (``truss/state``) or absolute for the global
    topics (``/clock``); ``type_name`` is the ROS type name (``truss_msgs/msg/TrussState``);
    ``qos`` is the profile its publishers offer and its recorders subscribe with.
    """

    name: str
    type_name: str
    qos: QoSProfile = field(compare=False, hash=False, repr=False)

    @property
    def is_global(self) -> bool:
        """Whether the name is absolute (``/clock``, ``/diagnostics``)."""
        return self.name.startswith('/')

    def resolve(self, namespace: str = '/') -> str:
        """Return the name resolved in ``namespace`` (``/rig_a``: ``/rig_a/truss/state``).

        Parameters
        ----------
        namespace
            The namespace of the node, absolute (``/`` for the default one).

        Returns
        -------
        str
            The absolute topic name; a global topic's name is returned as it is.
        """
        return resolve(self.name, namespace)

    def msg_class(self):
        """Return the message class of the topic (imported on first use)."""
        return message_class(self.type_name)


STATE = Topic('truss/state', 'truss_msgs/msg/TrussState', LOOP_QOS)
COMMAND = Topic('truss/force_command', 'truss_msgs/msg/ForceCommand', LOOP_QOS)
STATUS = Topic('truss/controller_status', 'truss_msgs/msg/ControllerStatus', LOOP_QOS)
CLOCK = Topic('/clock', 'rosgraph_msgs/msg/Clock', CLOCK_QOS)
DIAGNOSTICS = Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', DIAGNOSTICS_QOS)

LOOP_TOPICS = (STATE, COMMAND, STATUS)       # one publisher each, a step index in each message
RECORDED_TOPICS = LOOP_TOPICS + (CLOCK,)     # what a run's recording holds
TOPICS = RECORDED_TOPICS + (DIAGNOSTICS,)


def resolve(name: str, namespace: str = '/') -> str:
    """Resolve a topic name in a namespace, as rcl does for a node there.

    Parameters
    ----------
    name
        A topic name: relative (``truss/state``) or absolute (``/clock``).
    namespace
        The absolute namespace (``/rig_a``; ``/`` for the default one).

    Returns
    -------
    str
        An absolute name as it is, a relative one under ``namespace``.

    Examples
    --------
    >>> resolve('truss/state', '/rig_a'), resolve('/clock', '/rig_a')
    ('/rig_a/truss/state', '/clock')
    """
    if name.startswith('/'):
        return name
    return namespace.rstrip('/') + '/' + name


def find_topic(resolved_name: str) -> Optional[Tuple[Topic, str]]:
    """Find the contract topic of a resolved name, and the namespace it was resolved in.

    Parameters
    ----------
    resolved_name
        An absolute topic name, as a graph query or a recording gives it.

    Returns
    -------
    (Topic, str) or None
        The contract topic and the namespace (``'/rig_a/truss/state'`` -> (STATE,
        ``'/rig_a'``); ``'/truss/state'`` -> (STATE, ``'/'``); ``'/clock'`` -> (CLOCK,
        ``'/'``)), or None for a name not in the contract.
    """
    for topic in TOPICS:
        if topic.is_global:
            if resolved_name == topic.name:
                return topic, '/'
        elif resolved_name.startswith('/') and resolved_name.endswith('/' + topic.name):
            return topic, resolved_name[:-len(topic.name) - 1] or '/'
    return None


def wait_for_all_acked(publishers: Union[object, Iterable], seconds: Optional[float]) -> bool:
    """Wait until the reliable subscribers acknowledged every sample.

    For a writer about to be destroyed: one destroyed at once takes the samples a slow
    reader has not yet taken with it. Readers acknowledge in answer to the writer's periodic
    heartbeat: every 50 ms with the project's config/fastdds_profiles.xml, every 3 s with
    Fast DDS's default (then a wait of under 3 s runs out).

    Parameters
    ----------
    publishers
        One rclpy publisher (or :class:`FlowControlledPublisher`) or several, each its own
        writer; every matched reliable subscriber of each must acknowledge.
    seconds
        Wall seconds that bound the whole wait, shared by the publishers; None waits
        without end; 0 or less answers False at once ("not known to be acknowledged").

    Returns
    -------
    bool
        True if every subscriber of every publisher acknowledged within ``seconds``.
    """
    if seconds is not None and seconds <= 0.0:
        return False
    if hasattr(publishers, 'wait_for_all_acked'):
        publishers = [publishers]
    deadline = None if seconds is None else time.monotonic() + seconds
    for publisher in publishers:
        if isinstance(publisher, FlowControlledPublisher):
            publisher = publisher.publisher
        if deadline is None:
            timeout = Duration(nanoseconds=-1)
        else:
            timeout = Duration(nanoseconds=max(int((deadline - time.monotonic()) * 1e9), 0))
        if not publisher.wait_for_all_acked(timeout):
            return False
    return True


class FlowControlledPublisher:
    """A publisher on a reliable KEEP_ALL topic that survives a slow subscriber.

    When a subscriber (a recorder, say) lags so far that the writer's history is full, the
    middleware's publish fails after its blocking time. With ``wait`` (lockstep) the sample
    is offered again until it goes out: the loop runs at the pace of its slowest reader and
    loses nothing; after ``give_up_after`` wall seconds of failures the error is raised.
    Without (realtime) the sample is dropped and counted in ``dropped``.

    Parameters
    ----------
    publisher
        The rclpy publisher to wrap.
    wait
        Offer a sample again until it goes out (lockstep) instead of dropping it.
    give_up_after
        Wall seconds of failed publishes after which ``publish`` raises (with ``wait``).
    """

    def __init__(self, publisher, wait: bool, give_up_after: float = 60.0):
        self.publisher = publisher
        self.wait = wait
        self.give_up_after = give_up_after
        self.dropped = 0
        self.retries = 0

    def publish(self, msg) -> bool:
        """Publish ``msg``, retrying or dropping it while the writer's history is full.

        Parameters
        ----------
        msg
            A message, or its serialized bytes.

        Returns
        -------
        bool
            True once it went out, False if it was dropped (without ``wait``).

        Raises
        ------
        RCLError
            rclpy's, with ``wait``, when publishing has failed for ``give_up_after`` seconds.
        """
        deadline = None
        while True:
            try:
                self.publisher.publish(msg)
                return True
            except _rclpy.RCLError:
                if not self.wait:
                    self.dropped += 1
                    return False
                now = time.monotonic()
                deadline = deadline or now + self.give_up_after
                if now > deadline:
                    raise
                self.retries += 1

    @property
    def topic_name(self) -> str:
        """Resolved name of the underlying publisher's topic."""
        return self.publisher.topic_name

    def get_subscription_count(self) -> int:
        """Return the number of matched subscriptions of the underlying publisher.

        Returns
        -------
        int
            The count, as ``Publisher.get_subscription_count`` gives it.
        """
        return self.publisher.get_subscription_count()

    def wait_for_all_acked(self, seconds: Optional[float]) -> bool:
        """Wait until this publisher's reliable subscribers acknowledged every sample.

        Parameters
        ----------
        seconds
            Wall seconds the wait may take, as for :func:`wait_for_all_acked`.

        Returns
        -------
        bool
            True if every subscriber acknowledged in time.
        """
        return wait_for_all_acked(self, seconds)


def stamp_from_tau(tau: float, seconds_per_tau: float) -> Time:
    """Return the stamp of the simulation time t = tau * seconds_per_tau (from t = 0).

    Parameters
    ----------
    tau
        Nondimensional time tau = omega0 t of the plant.
    seconds_per_tau
        Seconds of simulation time per unit tau.

    Returns
    -------
    builtin_interfaces.msg.Time
        t in whole seconds and nanoseconds (rounded to the nearest ns).
    """
    t = tau * seconds_per_tau
    sec = math.floor(t)
    nanosec = int(round((t - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=int(sec), nanosec=nanosec)


def stamp_to_ns(stamp: Time) -> int:
    """Return a stamp as integer nanoseconds.

    Parameters
    ----------
    stamp
        A builtin_interfaces/Time.

    Returns
    -------
    int
        ``sec`` * 1e9 + ``nanosec``.
    """
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def finite(*values: float) -> bool:
    """Return True if every value is a finite number.

    Parameters
    ----------
    *values
        The numbers to check.

    Returns
    -------
    bool
        False if any is NaN or infinite (True for no values).
    """
    return all(math.isfinite(v) for v in values)
