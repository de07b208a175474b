"""The project's one MCAP reader, :class:`McapFile`.

``replay``, ``recheck``, ``analyze``, ``info`` and ``recover`` read recordings through it.
A finished, intact file (summary and footer, as the recorder writes on SIGINT/SIGTERM; its
summary CRC and every chunk's CRC matching) is read through its index
(``mcap.reader.SeekingReader``). Any other file is read linearly, record by record
(:mod:`truss_recording.salvage`): an unfinished one (the recorder was killed: no summary, no
footer, perhaps a torn last chunk) up to the last complete record, every message that
reached the disk; a damaged one (a bit flipped on disk) with every intact record, the damaged
ones skipped and named. :attr:`McapFile.complete` tells which, ``contents.end_offset``
where the readable part ends, ``contents.damage`` what was skipped and
:meth:`McapFile.unfinished_warning` what to tell the user. No rclpy here.
"""

from dataclasses import dataclass, field
import os
import struct
from typing import Dict, Iterable, Iterator, List, Optional, Tuple

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import (
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
    Statistics,
)

from truss_recording import salvage
from truss_recording.salvage import MAGIC_SIZE

MessageTuple = Tuple[Optional[Schema], Channel, Message]
MCAP_MAGIC = salvage.MCAP_MAGIC
DAMAGE_SHOWN = 3          # damaged parts a warning names


class McapReadError(ValueError):
    """A file that cannot be read as MCAP at all; the message says why."""


@dataclass
class McapContents:
    """What a file holds: its header, schemas, channels, message counts, time range, metadata.

    ``end_offset``: bytes of the file up to the end of its last complete record (the file
    size for a finished file); ``end_reason``: how a linear read ended; ``damage``: what a
    linear read skipped, one line per damaged part.
    """

    path: str
    size: int
    header: Optional[Header] = None
    schemas: Dict[int, Schema] = field(default_factory=dict)
    channels: Dict[int, Channel] = field(default_factory=dict)
    counts: Dict[int, int] = field(default_factory=dict)
    first_ns: Dict[int, int] = field(default_factory=dict)
    last_ns: Dict[int, int] = field(default_factory=dict)
    metadata: Dict[str, Dict[str, str]] = field(default_factory=dict)
    chunks: int = 0
    complete: bool = False
    end_offset: int = 0
    end_reason: str = ''
    damage: List[str] = field(default_factory=list)    # what was skipped, 'byte N: ...'
    summary_range: Optional[Tuple[int, int]] = None   # a finished file's, from its statistics

    @property
    def message_count(self) -> int:
        """Messages in the file."""
        return sum(self.counts.values())

    @property
    def start_ns(self) -> int:
        """Log time of the first message (0 without messages)."""
        if self.summary_range is not None:
            return self.summary_range[0]
        return min(self.first_ns.values(), default=0)

    @property
    def end_ns(self) -> int:
        """Log time of the last message (0 without messages)."""
        if self.summary_range is not None:
            return self.summary_range[1]
        return max(self.last_ns.values(), default=0)

    def count_message(self, message: Message) -> None:
        """Add one message to the counts and the time range."""
        cid = message.channel_id
        self.counts[cid] = self.counts.get(cid, 0) + 1
        t = message.log_time
        self.first_ns[cid] = min(t, self.first_ns.get(cid, t))
        self.last_ns[cid] = max(t, self.last_ns.get(cid, t))


def damage_text(damage: List[str], shown: Optional[int] = None) -> str:
    """Return the damaged parts joined by '; ', the first ``shown`` (DAMAGE_SHOWN) of them."""
    shown = DAMAGE_SHOWN if shown is None else shown
    more = len(damage) - shown
    return '; '.join(damage[:shown]) + (f'; and {more} more' if more > 0 else '')


def check_mcap_file(path: str) -> int:
    """Return the file's size in bytes; McapReadError if it is missing or not MCAP.

    A file is taken as MCAP when it starts with the MCAP magic, or with a damaged magic
    followed by an MCAP header record (:func:`truss_recording.salvage.header_follows`).
    """
    if not os.path.exists(path):
        raise McapReadError(f'{path}: no such file')
    try:
        with open(path, 'rb') as f:
            start = f.read(salvage.HEADER_PEEK)
    except OSError as exc:
        raise McapReadError(f'cannot read {path}: {exc.strerror}') from None
    if start[:MAGIC_SIZE] != MCAP_MAGIC and not salvage.header_follows(start):
        raise McapReadError(f'{path} is not an MCAP file (it does not start with the MCAP '
                            'magic)')
    return os.path.getsize(path)


def linear_records(path: str, contents: McapContents) -> Iterator[Tuple[object, Optional[Schema],
                                                                        Optional[Channel]]]:
    """Every intact record of ``path`` in file order, chunks opened, damage skipped.

    Yields (record, schema, channel) for messages and (record, None, None) for the others,
    filling ``contents`` as it goes, through :func:`truss_recording.salvage.scan`: a damaged
    record is skipped and named in ``contents.damage``; the end of the file inside a record
    ends the iteration (its offset and why in ``contents.end_offset`` and ``end_reason``); a
    footer ends it with ``contents.complete`` unchanged. The summary section's schemas and
    channels are not yielded again; when the file has an intact summary, they stand in for
    those lost in a damaged chunk. Works on any file from the recorder, finished or not.
    """
    result = salvage.Scan()
    summary = salvage.intact_summary(path)
    lost: Dict[int, int] = {}               # channel id -> messages without a channel record
    in_summary = False
    for _, record, inner in salvage.scan(path, result):
        contents.end_offset = result.end_offset
        if isinstance(record, Chunk):
            contents.chunks += 1
        for r in inner or [record]:
            if isinstance(r, DataEnd):
                in_summary = True
            elif in_summary and not isinstance(r, Footer):
                continue                    # the index of what was read already
            if isinstance(r, Header):
                contents.header = r
            elif isinstance(r, Schema):
                contents.schemas[r.id] = r
            elif isinstance(r, Channel):
                contents.channels[r.id] = r
            elif isinstance(r, Metadata):
                contents.metadata[r.name] = dict(r.metadata)
            elif isinstance(r, Message):
                channel = contents.channels.get(r.channel_id)
                if channel is None and summary is not None and \
                        r.channel_id in summary.channels:   # its record was in a damaged part
                    channel = summary.channels[r.channel_id]
                    schema = summary.schemas.get(channel.schema_id)
                    if schema is not None and schema.id not in contents.schemas:
                        contents.schemas[schema.id] = schema
                        yield schema, None, None
                    contents.channels[channel.id] = channel
                    yield channel, None, None
                if channel is None:
                    lost[r.channel_id] = lost.get(r.channel_id, 0) + 1
                    continue
                contents.count_message(r)
                yield r, contents.schemas.get(channel.schema_id), channel
                continue
            yield r, None, None
    contents.end_offset, contents.end_reason = result.end_offset, result.end_reason
    contents.damage = result.damage + [
        f'{n} messages of channel {cid}, whose channel record was in a damaged part: dropped'
        for cid, n in sorted(lost.items())]


def _indexed_contents(path: str, size: int) -> Optional[McapContents]:
    """Contents from the summary of a finished, intact file; None without a usable summary.

    Intact: the footer, end magic and summary CRC hold and every indexed chunk reads
    (:func:`truss_recording.salvage.intact_summary`, :func:`~truss_recording.salvage.
    damaged_chunks`); otherwise the file is read linearly, its damage named.
    """
    summary = salvage.intact_summary(path)
    if summary is None or not summary.chunk_indexes or summary.statistics is None or \
            salvage.damaged_chunks(path, summary):
        return None
    try:
        with open(path, 'rb') as f:
            reader = SeekingReader(f, validate_crcs=True)
            header = reader.get_header()
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except (McapError, struct.error, EOFError, ValueError, OSError):
        return None
    stats: Statistics = summary.statistics
    contents = McapContents(path, size, header, dict(summary.schemas), dict(summary.channels),
                            dict(stats.channel_message_counts), metadata=metadata,
                            chunks=stats.chunk_count, complete=True, end_offset=size,
                            end_reason='footer')
    contents.summary_range = (stats.message_start_time, stats.message_end_time)
    return contents


class McapFile:
    """A recording opened for reading, finished or not (see the module docstring)."""

    def __init__(self, path: str):
        self.path = path
        size = check_mcap_file(path)
        contents = _indexed_contents(path, size)
        if contents is None:
            contents = McapContents(path, size)
            for _ in linear_records(path, contents):
                pass
        self.contents = contents

    @property
    def complete(self) -> bool:
        """True when the file was finished (summary, index, footer)."""
        return self.contents.complete

    @property
    def channels(self) -> Dict[int, Channel]:
        """Channels by id."""
        return self.contents.channels

    @property
    def schemas(self) -> Dict[int, Schema]:
        """Schemas by id."""
        return self.contents.schemas

    @property
    def metadata(self) -> Dict[str, Dict[str, str]]:
        """Metadata records by name (``run``, ``run_parameters``, ``rosbag2``)."""
        return self.contents.metadata

    def topic_counts(self) -> Dict[str, int]:
        """Messages per topic."""
        out: Dict[str, int] = {}
        for cid, n in self.contents.counts.items():
            topic = self.channels[cid].topic
            out[topic] = out.get(topic, 0) + n
        return out

    def channel_time_ranges(self) -> Tuple[Dict[int, int], Dict[int, int]]:
        """Return the first and the last log time (ns) of each channel, by channel id.

        A finished file's summary has no per-channel times, so its messages are read once
        for them.
        """
        c = self.contents
        if c.complete and not c.first_ns:
            for _, channel, message in self.messages(log_time_order=False):
                t = message.log_time
                c.first_ns[channel.id] = min(t, c.first_ns.get(channel.id, t))
                c.last_ns[channel.id] = max(t, c.last_ns.get(channel.id, t))
        return c.first_ns, c.last_ns

    def unfinished_warning(self) -> Optional[str]:
        """None for a finished, intact file, else what is missing or damaged and what was read.

        At most :data:`DAMAGE_SHOWN` damaged parts are named (``contents.damage`` has all).
        """
        if self.complete:
            return None
        c = self.contents
        if c.end_reason != 'footer':
            state = ('unfinished (no summary or footer: its recorder did not finish it)'
                     + (' and damaged' if c.damage else ''))
        else:
            state = 'damaged' if c.damage else 'without a summary (no index)'
        return (f'{self.path} is {state}; read {c.message_count} messages up to byte '
                f'{c.end_offset} of {c.size} ({c.end_reason})'
                + (f'; damage: {damage_text(c.damage)}' if c.damage else '')
                + '; scripts/recover rewrites it as a complete file')

    def messages(self, topics: Optional[Iterable[str]] = None, start_ns: Optional[int] = None,
                 log_time_order: bool = True) -> Iterator[MessageTuple]:
        """Yield (schema, channel, message) of ``topics`` (all when None) from ``start_ns`` on."""
        wanted = None if topics is None else set(topics)
        if self.complete:
            with open(self.path, 'rb') as f:
                yield from SeekingReader(f).iter_messages(
                    topics=None if wanted is None else sorted(wanted), starting_at=start_ns,
                    log_time_order=log_time_order)
            return
        chosen: List[MessageTuple] = []
        for message, schema, channel in linear_records(self.path,
                                                       McapContents(self.path,
                                                                    self.contents.size)):
            if channel is None or (wanted is not None and channel.topic not in wanted):
                continue
            if start_ns is not None and message.log_time < start_ns:
                continue
            if log_time_order:
                chosen.append((schema, channel, message))
            else:
                yield schema, channel, message
        chosen.sort(key=lambda item: item[2].log_time)
        yield from chosen

    def decoded_messages(self, topics: Optional[Iterable[str]] = None):
        """(channel, message, decoded ROS message) in file order, decoded from the schemas."""
        from mcap_ros2.decoder import DecoderFactory
        factory = DecoderFactory()
        decoders = {}
        for schema, channel, message in self.messages(topics, log_time_order=False):
            if channel.id not in decoders:
                decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
            decoder = decoders[channel.id]
            if decoder is not None:
                yield channel, message, decoder(message.data)
