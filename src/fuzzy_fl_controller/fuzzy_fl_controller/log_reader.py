"""Read a recorded run (MCAP, rosbag2 flavour) back into arrays for analysis and checks."""

from dataclasses import dataclass, field
from typing import Dict, List

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
import numpy as np

from fuzzy_fl_controller.closed_loop import Trajectory

STATE_FIELDS = ('step', 'tau', 'x', 'x_dot', 'force')


@dataclass
class RunLog:
    """The truss topics of one recorded run, one array per field, in recorded order."""

    path: str
    states: Dict[str, np.ndarray]
    commands: Dict[str, np.ndarray]
    status: Dict[str, np.ndarray]
    metadata: Dict[str, Dict[str, str]]
    counts: Dict[str, int] = field(default_factory=dict)
    truncated: bool = False

    def trajectory(self) -> Trajectory:
        """The state samples in step order, as scripts/simulate writes them."""
        order = np.argsort(self.states['step'], kind='stable')
        s = {k: v[order] for k, v in self.states.items()}
        return Trajectory(s['tau'], s['x'], s['x_dot'], s['force'],
                          np.full(len(order), np.nan))


def iter_records(path: str):
    """(channel, message record, decoded message) for every message, and metadata, in file order.

    Streams the file record by record, so a file whose recorder was killed (no summary, a
    cut-off last chunk) yields everything up to its last complete chunk. Yields
    ('metadata', name, dict) for metadata records; ``truncated`` is reported last as
    ('end', truncated, None).
    """
    decoders = DecoderFactory()
    schemas, channels, cache = {}, {}, {}
    truncated = False
    with open(path, 'rb') as f:
        try:
            for record in StreamReader(f, emit_chunks=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels[record.channel_id]
                    if channel.id not in cache:
                        cache[channel.id] = decoders.decoder_for(
                            channel.message_encoding, schemas[channel.schema_id])
                    yield channel, record, cache[channel.id](record.data)
                elif isinstance(record, Metadata):
                    yield 'metadata', record.name, dict(record.metadata)
        except (EndOfFile, McapError):
            truncated = True
    yield 'end', truncated, None


def read_run(path: str) -> RunLog:
    """Decode the state, command and status messages and the metadata of a run file.

    Reads files whose recorder was killed too: every complete chunk counts
    (``RunLog.truncated`` tells).
    """
    rows: Dict[str, List] = {'/truss/state': [], '/truss/force_command': [],
                             '/truss/controller_status': []}
    counts: Dict[str, int] = {}
    metadata: Dict[str, Dict[str, str]] = {}
    truncated = False
    for channel, message, msg in iter_records(path):
        if channel == 'metadata':
            metadata[message] = msg
            continue
        if channel == 'end':
            truncated = message
            continue
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if channel.topic == '/truss/state':
            rows[channel.topic].append((msg.step, msg.tau, msg.x, msg.x_dot, msg.force,
                                        message.log_time, message.publish_time))
        elif channel.topic == '/truss/force_command':
            rows[channel.topic].append((msg.step, msg.force, message.log_time))
        elif channel.topic == '/truss/controller_status':
            rows[channel.topic].append((msg.step, msg.error, msg.s, msg.disturbance_estimate,
                                        msg.force, float(msg.saturated), msg.mode))
    states = _columns(rows['/truss/state'], STATE_FIELDS + ('log_time', 'publish_time'))
    commands = _columns(rows['/truss/force_command'], ('step', 'force', 'log_time'))
    status = _columns(rows['/truss/controller_status'],
                      ('step', 'error', 's', 'disturbance_estimate', 'force', 'saturated',
                       'mode'))
    return RunLog(path, states, commands, status, metadata, counts, truncated)


def _columns(rows: List[tuple], names) -> Dict[str, np.ndarray]:
    if not rows:
        return {n: np.array([]) for n in names}
    cols = list(zip(*rows))
    return {n: np.array(c) for n, c in zip(names, cols)}
