"""The MCAP player: a recorded run (MCAP) played back onto its ROS topics.

As rosbag2_py's Player under ``ros2 bag play`` (``scripts/replay`` is the command).

The ``mcap_player`` node (:class:`McapPlayer`) republishes every message with its recorded
timing (log-time deltas scaled by 1/rate), publishing the serialized bytes straight from the
file (nothing is decoded or re-encoded), with the QoS the channel's publishers offered when it
was recorded (metadata ``offered_qos_profiles``; reliability and durability as recorded,
history as recorded when the recording knows it, else that of the truss topics: keep all).

:class:`PlayOptions` are those of ``ros2 bag play`` (rate, loop, clock, topics, start
offset, delay, wait for all acked) plus wait for subscribers; ``scripts/replay`` explains each.
:func:`open_recording` checks a file and the options before anything is published;
:func:`play` runs the node, SIGINT and SIGTERM ending it cleanly.
"""

from dataclasses import dataclass
import signal
import time
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple

import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from truss_recording import mcap_format
from truss_recording.parts import open_mcap
from truss_recording.reader import McapReadError
from truss_runtime import contract
from truss_runtime.contract import CLOCK, LOOP_QOS, FlowControlledPublisher
from truss_runtime.signals import raise_keyboard_interrupt

PUBLISH_GIVE_UP = 60.0    # seconds a message may wait for a full writer history


class ReplayError(RuntimeError):
    """The recording cannot be played as asked; the message says why."""


@dataclass
class ChannelInfo:
    """One recorded topic: its message type and the QoS to publish it with."""

    topic: str
    msgtype: str
    qos: QoSProfile
    count: int


# ----------------------------------------------------------------- reading the recording


def message_class(msgtype: str):
    """Return the installed class of ``pkg/msg/Type`` (ReplayError if it is not installed)."""
    try:
        return contract.message_class(msgtype)
    except (ImportError, AttributeError):
        raise ReplayError(f"message type '{msgtype}' is not installed (source "
                          'scripts/env.sh or install/setup.bash)') from None


def publisher_qos(offered_yaml: Optional[str]) -> QoSProfile:
    """Return the QoS for replaying a channel (:func:`~truss_recording.mcap_format.replay_qos`).

    Without usable offers: the truss topics' LOOP_QOS (keep all), which never drops one.
    """
    return mcap_format.replay_qos(offered_yaml or '', LOOP_QOS)


class Recording:
    """An MCAP file opened for playback: its channels, time range and message stream.

    Read through :class:`truss_recording.reader.McapFile`: a file without a summary
    (recorder killed) is read linearly up to its last complete record, with a warning; a
    recording split into several files plays as one
    (:func:`truss_recording.parts.open_mcap`).
    """

    def __init__(self, path: str):
        self.path = path
        try:
            self.file = open_mcap(path)
        except McapReadError as exc:
            raise ReplayError(str(exc)) from None
        self.warning = self.file.unfinished_warning()
        contents = self.file.contents
        if contents.message_count == 0:
            raise ReplayError(f'{path} holds no complete message')
        self.start_ns, self.end_ns = contents.start_ns, contents.end_ns
        self.channels: Dict[str, ChannelInfo] = {}
        for channel in contents.channels.values():
            if channel.message_encoding != 'cdr':
                continue     # not a ROS 2 message: nothing to publish it with
            schema = contents.schemas.get(channel.schema_id)
            self.channels[channel.topic] = ChannelInfo(
                channel.topic, schema.name if schema else '',
                publisher_qos(channel.metadata.get('offered_qos_profiles')),
                contents.counts.get(channel.id, 0))
        if not self.channels:
            raise ReplayError(f'{path} has no ROS 2 (cdr) channel')

    @property
    def duration_ns(self) -> int:
        """Log time from the first to the last message."""
        return self.end_ns - self.start_ns

    def messages(self, topics: Sequence[str], start_ns: int) -> Iterator[Tuple[str, int,
                                                                               bytes]]:
        """(topic, log_time, serialized data) of ``topics`` from ``start_ns``, in log order."""
        if not topics:
            return
        for _, channel, message in self.file.messages(topics, start_ns, log_time_order=True):
            yield channel.topic, message.log_time, message.data


# ----------------------------------------------------------------- the player node


@dataclass
class PlayOptions:
    """What to play and how (the command line options)."""

    rate: float = 1.0
    loop: bool = False
    clock_hz: Optional[float] = None
    topics: Optional[List[str]] = None
    start_offset: float = 0.0
    delay: float = 0.0
    wait_for_subscribers: int = 0
    wait_for_all_acked_ms: int = -1


def select_topics(recording: Recording, options: PlayOptions) -> List[str]:
    """Return the topics to replay; an unknown topic raises ReplayError."""
    recorded = sorted(recording.channels)
    if options.topics:
        unknown = [t for t in options.topics if t not in recording.channels]
        if unknown:
            raise ReplayError(f"topic '{unknown[0]}' is not in {recording.path} (recorded: "
                              + ', '.join(recorded) + ')')
        topics = list(dict.fromkeys(options.topics))
    else:
        topics = recorded
    if options.clock_hz is not None and CLOCK.name in topics:
        topics.remove(CLOCK.name)     # --clock publishes the playback time instead
    return topics


class McapPlayer(Node):
    """Publishes a recording's messages, serialized, with their recorded timing."""

    def __init__(self, recording: Recording, options: PlayOptions):
        super().__init__('mcap_player')
        self.recording = recording
        self.options = options
        self.topics = select_topics(recording, options)
        self.publishers_by_topic = {
            t: FlowControlledPublisher(
                self.create_publisher(message_class(recording.channels[t].msgtype), t,
                                      recording.channels[t].qos),
                wait=True, give_up_after=PUBLISH_GIVE_UP)
            for t in self.topics}
        self.clock_pub = None
        if options.clock_hz is not None:
            from rosgraph_msgs.msg import Clock
            self.clock_class = Clock
            self.clock_pub = self.create_publisher(Clock, CLOCK.name, CLOCK.qos)
        self.start_ns = recording.start_ns + int(round(options.start_offset * 1e9))
        self.published = 0
        self.clock_published = 0

    def wait_for_subscribers(self) -> None:
        """Block until every replayed topic has the requested number of subscriptions."""
        n = self.options.wait_for_subscribers
        if n <= 0:
            return
        publishers = list(self.publishers_by_topic.values())
        if self.clock_pub is not None:
            publishers.append(self.clock_pub)
        self.get_logger().info(f'waiting for {n} subscriber(s) on '
                               + ', '.join(p.topic_name for p in publishers))
        while any(p.get_subscription_count() < n for p in publishers):
            time.sleep(0.01)

    def _publish_clock(self, ns: int) -> None:
        msg = self.clock_class()
        msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
        self.clock_pub.publish(msg)
        self.clock_published += 1

    @property
    def publish_retries(self) -> int:
        """Publishes offered again because a writer's history was full."""
        return sum(p.retries for p in self.publishers_by_topic.values())

    def _publish(self, publisher: FlowControlledPublisher, data: bytes) -> None:
        """Publish serialized ``data``; offer it again while the writer's history is full.

        A reliable KEEP_ALL writer whose subscriber lags fails a publish after its blocking
        time: playback then waits for the subscriber rather than lose the message.
        """
        try:
            publisher.publish(data)
        except _rclpy.RCLError:
            raise ReplayError(f'{publisher.topic_name}: a publish kept failing for '
                              f'{PUBLISH_GIVE_UP:g} s (subscriber stuck?)') from None

    def play_once(self) -> None:
        """One pass over the recording from the start offset."""
        rate = self.options.rate
        clock_period = (1.0 / self.options.clock_hz) if self.clock_pub is not None else None
        wall_base = time.monotonic()
        next_clock = wall_base

        def position(wall: float) -> int:
            ns = self.start_ns + int((wall - wall_base) * rate * 1e9)
            return min(ns, self.recording.end_ns)

        for topic, log_time, data in self.recording.messages(self.topics, self.start_ns):
            due = wall_base + (log_time - self.start_ns) / (rate * 1e9)
            while clock_period is not None and next_clock <= due:
                _sleep_until(next_clock)
                self._publish_clock(position(next_clock))
                next_clock += clock_period
            _sleep_until(due)
            self._publish(self.publishers_by_topic[topic], data)
            self.published += 1
        if clock_period is not None:   # the clock runs to the end of the recording
            end_due = wall_base + (self.recording.end_ns - self.start_ns) / (rate * 1e9)
            while next_clock < end_due:
                _sleep_until(next_clock)
                self._publish_clock(position(next_clock))
                next_clock += clock_period
            _sleep_until(end_due)
            self._publish_clock(self.recording.end_ns)

    def play(self) -> None:
        """Play (in a loop if asked), then wait for the acknowledgements if asked."""
        self.wait_for_subscribers()
        first = True
        start = time.monotonic()
        while first or self.options.loop:
            first = False
            if self.options.delay > 0:
                time.sleep(self.options.delay)
            self.play_once()
        elapsed = time.monotonic() - start
        self.get_logger().info(
            f'played {self.published} messages in {elapsed:.3f} s '
            f'({self.published / max(elapsed, 1e-9):.0f} msg/s)'
            + (f', /clock {self.clock_published} times' if self.clock_pub else '')
            + (f', {self.publish_retries} publish retries' if self.publish_retries else ''))
        self.wait_for_acks()

    def wait_for_acks(self) -> bool:
        """ros2 bag play --wait-for-all-acked: wait for the reliable subscribers."""
        ms = self.options.wait_for_all_acked_ms
        if ms < 0:
            return True
        reliable = [p for t, p in self.publishers_by_topic.items()
                    if self.recording.channels[t].qos.reliability == ReliabilityPolicy.RELIABLE]
        ok = contract.wait_for_all_acked(reliable, None if ms == 0 else ms / 1000.0)
        if not ok:
            self.get_logger().warn(f'not every message was acknowledged within {ms} ms')
        return ok


def _sleep_until(deadline: float) -> None:
    delay = deadline - time.monotonic()
    if delay > 0:
        time.sleep(delay)


# ----------------------------------------------------------------- opening and playing


def open_recording(path: str, options: PlayOptions,
                   warn: Callable[[str], None]) -> Recording:
    """``path`` opened for playing with ``options``, checked before anything is published.

    Raises ReplayError for a missing or unreadable file, an unknown topic, a message type that
    is not installed or a start offset past the end; ``warn`` gets what an unfinished file
    lacks.
    """
    recording = Recording(path)
    for t in select_topics(recording, options):
        message_class(recording.channels[t].msgtype)
    if recording.warning:
        warn(recording.warning)
    if options.start_offset * 1e9 > recording.duration_ns:
        raise ReplayError(f'--start-offset {options.start_offset:g} s is past the end of '
                          f'the recording ({recording.duration_ns / 1e9:g} s long)')
    return recording


def play(recording: Recording, options: PlayOptions) -> None:
    """Play ``recording`` on an ``mcap_player`` node: init, play, destroy, shut down.

    As truss_runtime.spin.spin_node: SIGINT and SIGTERM end playback cleanly (logged
    with the number of messages published). Raises ReplayError when a publish keeps failing
    (a stuck subscriber).
    """
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    previous = {sig: signal.signal(sig, raise_keyboard_interrupt)
                for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        node = McapPlayer(recording, options)
        node.get_logger().info(
            f'playing {recording.path}: ' + ', '.join(
                f'{t} ({recording.channels[t].count})' for t in node.topics)
            + f'; {recording.duration_ns / 1e9:.3f} s at rate {options.rate:g}'
            + (f', /clock at {options.clock_hz:g} Hz' if options.clock_hz else ''))
        node.play()
    except KeyboardInterrupt:
        if node is not None:
            node.get_logger().info(f'interrupted after {node.published} messages')
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
