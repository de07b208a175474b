"""``mcap_recorder`` node: records the truss topics to one MCAP file per run.

    ros2 run fuzzy_fl_controller recorder_node --ros-args -p output:=run.mcap

The file is what ``ros2 bag record -s mcap`` writes (see :mod:`mcap_format`), so
``ros2 bag play``/``info``, Foxglove and PlotJuggler open it. Messages are stored as the
serialized bytes received (raw subscriptions, nothing re-encoded); log time = receive time
of the node's clock, publish time = the message's header stamp (``/clock``: its time).

Durability: chunks of at most ``chunk_size`` bytes, and the open chunk is closed and the
file flushed every ``flush_period`` seconds, so a recorder killed with SIGKILL loses at
most the last ``flush_period`` seconds (or one chunk) of messages; everything before reads
back. On SIGINT/SIGTERM the recorder first takes the messages already on their way (until
none came for ``drain_quiet`` seconds, at most ``drain_limit``), so a recorder stopped right
after its publishers loses nothing; then the file is finished properly (statistics, summary,
``rosbag2`` record).
"""

import os
import struct
import time
from typing import Optional

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from truss_msgs.msg import ControllerStatus, ForceCommand, TrussState
from mcap.writer import CompressionType, Writer

from fuzzy_fl_controller import mcap_format
from truss_plant.parameters import DOUBLE, INTEGER, STRING, STRING_ARRAY, ParamSpec
from truss_plant.node_runtime import spin_node, StartupError
from truss_plant.ros_parameters import declare_validated
from truss_plant.topics import CLOCK_QOS, LOOP_QOS

MSG_CLASSES = {'truss_msgs/msg/TrussState': TrussState,
               'truss_msgs/msg/ForceCommand': ForceCommand,
               'truss_msgs/msg/ControllerStatus': ControllerStatus,
               'rosgraph_msgs/msg/Clock': ClockMsg}


def recorded_type(topic: str) -> Optional[str]:
    """Message type of a recordable topic: a truss topic (in the default namespace or any
    other, '/rig_a/truss/state'), or /clock; None for any other name."""
    if topic in mcap_format.TRUSS_TOPIC_TYPES:
        return mcap_format.TRUSS_TOPIC_TYPES[topic]
    for name, msgtype in mcap_format.TRUSS_TOPIC_TYPES.items():
        if name.startswith('/truss/') and topic.startswith('/') and topic.endswith(name):
            return msgtype
    return None


RECORDER_PARAMS = [
    ParamSpec('output', STRING, '', 'MCAP file to write (default: '
              'truss_<wall time>.mcap in the working directory); must not exist.',
              read_only=True),
    ParamSpec('topics', STRING_ARRAY, list(mcap_format.TRUSS_TOPIC_TYPES),
              'Topics to record; any of ' + ', '.join(mcap_format.TRUSS_TOPIC_TYPES) + ', the '
              'truss topics also in a namespace (e.g. /rig_a/truss/state).',
              check=lambda t: len(t) > 0 and all(recorded_type(name) for name in t),
              check_text='non-empty, each a truss topic', read_only=True),
    ParamSpec('chunk_size', INTEGER, 1 << 20, 'Largest MCAP chunk, bytes.',
              minimum=1024, maximum=1 << 30, read_only=True),
    ParamSpec('compression', STRING, 'zstd', 'Chunk compression.',
              choices=('zstd', 'lz4', 'none'), read_only=True),
    ParamSpec('flush_period', DOUBLE, 1.0, 'Close the open chunk and flush the file at least '
              'this often (wall seconds): the most a SIGKILL can lose.',
              minimum=0.0, exclusive_minimum=True, read_only=True),
    ParamSpec('drain_quiet', DOUBLE, 0.2, 'On SIGINT/SIGTERM: keep taking messages until '
              'none came for this many seconds (0: stop at once, as ros2 bag record).',
              minimum=0.0, read_only=True),
    ParamSpec('drain_limit', DOUBLE, 5.0, 'On SIGINT/SIGTERM: take messages for at most this '
              'many seconds before finishing the file.', minimum=0.0, read_only=True),
    ParamSpec('run_parameters_file', STRING, '', 'ROS parameter file of the run, stored '
              "verbatim as metadata 'run_parameters'.", read_only=True),
    ParamSpec('run_metadata', STRING_ARRAY, [''], "key=value pairs stored as metadata 'run' "
              '(e.g. time_mode, git revision).', read_only=True),
]

_COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}
_HEADER_STAMP = struct.Struct('<iI')   # builtin_interfaces/Time right after the CDR header


def stamp_ns(data: bytes) -> int:
    """Header stamp of a serialized message whose first field is a Time (all recorded types).

    CDR: 4 bytes encapsulation, then int32 sec and uint32 nanosec, little endian.
    """
    sec, nanosec = _HEADER_STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


def _to_rosbags_qos(profile):
    """rosbag2's record of an offered rclpy QoSProfile (the policies are separate enums)."""
    history = 'keep_all' if profile.history == HistoryPolicy.KEEP_ALL else 'keep_last'
    reliability = ('best_effort' if profile.reliability == ReliabilityPolicy.BEST_EFFORT
                   else 'reliable')
    durability = ('transient_local' if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                  else 'volatile')
    return mcap_format.qos(history, profile.depth, reliability, durability)


class McapRecorderNode(Node):
    """Raw subscriptions to the truss topics, written into one MCAP file."""

    def __init__(self):
        super().__init__('mcap_recorder')
        p = declare_validated(self, RECORDER_PARAMS)
        self.params = p
        path = p['output'] or f"truss_{time.strftime('%Y%m%d_%H%M%S')}.mcap"
        if os.path.exists(path):
            raise StartupError(f"parameter 'output' = {path!r}: the file exists; "
                               'the recorder never overwrites a run')
        self.path = path
        self.store = mcap_format.truss_typestore()
        self.stream = open(path, 'xb')
        self.writer = Writer(self.stream, chunk_size=p['chunk_size'],
                             compression=_COMPRESSION[p['compression']])
        self.writer.start(profile='ros2', library='truss-fuzzy-fl mcap_recorder')
        self._write_run_metadata()
        self.schemas = {}
        self.channels = {}
        self.counts = {}
        self.sequence = 0
        self.first_ns = None
        self.last_ns = 0
        self.last_arrival = time.monotonic()
        self.finished = False
        for topic in p['topics']:
            msgtype = recorded_type(topic)
            qos = CLOCK_QOS if topic == '/clock' else LOOP_QOS
            self.create_subscription(MSG_CLASSES[msgtype], topic,
                                     lambda data, t=topic: self._on_message(t, data),
                                     qos, raw=True)
        self.create_timer(p['flush_period'], self.writer.flush,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"recording {', '.join(p['topics'])} to {path}")

    def _write_run_metadata(self) -> None:
        p = self.params
        if p['run_parameters_file']:
            with open(p['run_parameters_file'], encoding='utf-8') as f:
                self.writer.add_metadata('run_parameters', {'yaml': f.read()})
        pairs = dict(item.split('=', 1) for item in p['run_metadata'] if '=' in item)
        if pairs:
            self.writer.add_metadata('run', pairs)

    def _channel(self, topic: str) -> int:
        msgtype = recorded_type(topic)
        if msgtype not in self.schemas:
            self.schemas[msgtype] = self.writer.register_schema(
                msgtype, 'ros2msg', mcap_format.schema_text(self.store, msgtype).encode())
        offered = [_to_rosbags_qos(info.qos_profile)
                   for info in self.get_publishers_info_by_topic(topic)]
        self.channels[topic] = (self.writer.register_channel(
            topic, 'cdr', self.schemas[msgtype],
            {'offered_qos_profiles': mcap_format.offered_qos_yaml(offered)}), offered)
        self.counts[topic] = 0
        return self.channels[topic][0]

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.finished:
            return
        channel = self.channels[topic][0] if topic in self.channels else self._channel(topic)
        now = self.get_clock().now().nanoseconds
        self.sequence += 1
        self.writer.add_message(channel, log_time=now, data=data, publish_time=stamp_ns(data),
                                sequence=self.sequence)
        self.counts[topic] += 1
        self.last_arrival = time.monotonic()
        if self.first_ns is None:
            self.first_ns = now
        self.last_ns = now

    def drain(self, executor) -> None:
        """Take the messages already on their way: until ``drain_quiet`` s pass without one."""
        quiet, now = self.params['drain_quiet'], time.monotonic()
        limit = now + self.params['drain_limit']
        while quiet > 0.0 and now < limit and now - self.last_arrival < quiet:
            executor.spin_once(timeout_sec=min(quiet, 0.05))
            now = time.monotonic()

    def finish(self) -> None:
        """Write the rosbag2 record, statistics and summary; close the file."""
        if self.finished:
            return
        self.finished = True
        topics = [{'name': t, 'type': recorded_type(t), 'qos': offered,
                   'type_hash': self.store.hash_rihs01(recorded_type(t)),
                   'count': self.counts[t]} for t, (_, offered) in self.channels.items()]
        self.writer.add_metadata('rosbag2', {
            'serialized_metadata': mcap_format.rosbag2_serialized_metadata(
                os.path.basename(self.path), self.first_ns or 0, self.last_ns, topics)})
        self.writer.finish()
        self.stream.close()
        self.get_logger().info(f'wrote {self.path}: ' + ', '.join(
            f'{t} {n}' for t, n in self.counts.items()))

    def destroy_node(self) -> None:
        """Finish the file, then destroy."""
        self.finish()
        super().destroy_node()


def main(args=None) -> int:
    """Entry point of ``ros2 run fuzzy_fl_controller recorder_node``."""
    return spin_node(McapRecorderNode, 'mcap_recorder', args)


if __name__ == '__main__':
    raise SystemExit(main())
