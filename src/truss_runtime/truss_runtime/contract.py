"""The topic contract between plant, controller, recorder and tools: names, types, QoS,
stamps, and the publisher that survives a slow subscriber.

Names are relative (as in ros2/demos), so ``--ros-args -r __ns:=/rig_a`` moves a
plant-controller pair to ``/rig_a/truss/...``; in the default namespace they are
``/truss/...``. ``/clock`` and ``/diagnostics`` stay absolute, as the ROS conventions want.

QoS, and why (see the README's topic contract):

* ``truss/state``, ``truss/force_command``, ``truss/controller_status``: RELIABLE,
  KEEP_ALL, VOLATILE (``LOOP_QOS``): in lockstep a lost sample stalls the handshake and a
  recorder must see every step; :class:`FlowControlledPublisher` turns a full history into
  backpressure (lockstep) or a counted drop (realtime). Volatile: a late joiner must never
  act on an old state or force.
* the controller's state subscription: RELIABLE, KEEP_LAST 1 (``LATEST_QOS``).
* ``/clock``: RELIABLE, KEEP_LAST 1; only the newest time matters.
* ``/diagnostics``: the default depth 10, as diagnostic_aggregator and rqt expect.
"""

import math
import time

from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

STATE_TOPIC = 'truss/state'
COMMAND_TOPIC = 'truss/force_command'
STATUS_TOPIC = 'truss/controller_status'
CLOCK_TOPIC = '/clock'
DIAGNOSTICS_TOPIC = '/diagnostics'

LOOP_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
STATUS_QOS = LOOP_QOS
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)


class FlowControlledPublisher:
    """A publisher on a reliable KEEP_ALL topic that survives a slow subscriber.

    When a subscriber (a recorder, say) lags so far that the writer's history is full, the
    middleware's publish fails after its blocking time. With ``wait`` (lockstep) the sample
    is offered again until it goes out: the loop runs at the pace of its slowest reader and
    loses nothing. Without (realtime) the sample is dropped and counted in ``dropped``.
    """

    def __init__(self, publisher, wait: bool, give_up_after: float = 60.0):
        self.publisher = publisher
        self.wait = wait
        self.give_up_after = give_up_after
        self.dropped = 0
        self.retries = 0

    def publish(self, msg) -> bool:
        """Publish ``msg``; False if it was dropped."""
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

    def get_subscription_count(self) -> int:
        """Matched subscriptions of the underlying publisher."""
        return self.publisher.get_subscription_count()

    def wait_for_all_acked(self, seconds: float) -> bool:
        """Wait at most ``seconds`` (wall) until every matched reliable subscriber has
        acknowledged every sample published; True if they all have.

        For a writer about to be destroyed: one destroyed at once takes the samples a slow
        reader has not yet taken with it. Readers acknowledge in answer to the writer's
        periodic heartbeat: every 50 ms with the project's config/fastdds_profiles.xml, every
        3 s with Fast DDS's default (then a wait of under 3 s runs out).
        """
        if seconds <= 0.0:
            return False
        return self.publisher.wait_for_all_acked(Duration(nanoseconds=int(seconds * 1e9)))


def stamp_from_tau(tau: float, seconds_per_tau: float) -> Time:
    """builtin_interfaces/Time of simulation time tau * seconds_per_tau (from t = 0)."""
    t = tau * seconds_per_tau
    sec = math.floor(t)
    nanosec = int(round((t - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=int(sec), nanosec=nanosec)


def stamp_to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def finite(*values: float) -> bool:
    """True if every value is a finite number."""
    return all(math.isfinite(v) for v in values)
