"""The project's one MCAP reader, :class:`McapFile`.

``replay``, ``recheck``, ``analyze``, ``info`` and ``recover`` read recordings through it.
A finished file (summary and footer, as the recorder writes on SIGINT/SIGTERM) is read through
its index (``mcap.reader.SeekingReader``). An unfinished one (the recorder was killed: no
summary, no footer, perhaps a torn last chunk) is read linearly, record by record, with the
``mcap`` library's streaming reader, up to the last complete record: every message that
reached the disk. :attr:`McapFile.complete` tells which, :attr:`McapFile.end_offset` where
the readable part ends and :meth:`McapFile.unfinished_warning` what to tell the user.
No rclpy here.
"""

from dataclasses import dataclass, field
import os
import struct
from typing import Dict, Iterable, Iterator, List, Optional, Tuple

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema, Statistics
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk

MessageTuple = Tuple[Optional[Schema], Channel, Message]
MCAP_MAGIC = b'\x89MCAP0\r\n'


class McapReadError(ValueError):
    """A file that cannot be read as MCAP at all; the message says why."""


class _CountingStream:
    """A binary stream that counts the bytes read from it (the offset in the file)."""

    def __init__(self, stream):
        self.stream = stream
        self.offset = 0

    def read(self, n: int = -1) -> bytes:
        data = self.stream.read(n)
        self.offset += len(data)
        return data


@dataclass
class McapContents:
    """What a file holds: its header, schemas, channels, message counts, time range, metadata.

    ``end_offset``: bytes of the file up to the end of its last complete record (the file
    size for a finished file); ``end_reason``: how a linear read ended.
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


def check_mcap_file(path: str) -> int:
    """Return the file's size in bytes; McapReadError if it is missing or not MCAP.

    A file is taken as MCAP when it starts with the MCAP magic.
    """
    if not os.path.exists(path):
        raise McapReadError(f'{path}: no such file')
    try:
        with open(path, 'rb') as f:
            magic = f.read(MAGIC_SIZE)
    except OSError as exc:
        raise McapReadError(f'cannot read {path}: {exc.strerror}') from None
    if magic != MCAP_MAGIC:
        raise McapReadError(f'{path} is not an MCAP file (it does not start with the MCAP '
                            'magic)')
    return os.path.getsize(path)


def linear_records(path: str, contents: McapContents) -> Iterator[Tuple[object, Optional[Schema],
                                                                        Optional[Channel]]]:
    """Every record of ``path`` in file order, chunks opened, up to the last complete one.

    Yields (record, schema, channel) for messages and (record, None, None) for the others,
    filling ``contents`` as it goes; a torn or cut-off record ends the iteration (its
    offset and why in ``contents.end_offset`` and ``end_reason``), a footer ends it with
    ``contents.complete`` unchanged. Works on any file from the recorder, finished or not.
    """
    with open(path, 'rb') as f:
        stream = _CountingStream(f)
        reader = StreamReader(stream, emit_chunks=True, validate_crcs=True)
        records = reader.records
        contents.end_offset = 0
        while True:
            try:
                record = next(records)
                inner = breakup_chunk(record, validate_crc=True) if isinstance(
                    record, Chunk) else [record]
            except StopIteration:
                contents.end_reason = 'footer'
                return
            except (McapError, struct.error, EOFError, ValueError) as exc:
                at = contents.end_offset
                if at >= contents.size:
                    contents.end_reason = 'the file ends after a complete record, without footer'
                elif stream.offset >= contents.size:
                    contents.end_reason = (f'the file ends inside the record at byte {at} '
                                           f'({contents.size - at} bytes of it)')
                else:
                    contents.end_reason = f'a damaged record at byte {at} ({exc})'
                return
            contents.end_offset = stream.offset
            if isinstance(record, Chunk):
                contents.chunks += 1
            for r in inner:
                if isinstance(r, Header):
                    contents.header = r
                elif isinstance(r, Schema):
                    contents.schemas[r.id] = r
                elif isinstance(r, Channel):
                    contents.channels[r.id] = r
                elif isinstance(r, Metadata):
                    contents.metadata[r.name] = dict(r.metadata)
                elif isinstance(r, Message):
                    contents.count_message(r)
                    channel = contents.channels.get(r.channel_id)
                    schema = contents.schemas.get(channel.schema_id) if channel else None
                    yield r, schema, channel
                    continue
                yield r, None, None


def _indexed_contents(path: str, size: int) -> Optional[McapContents]:
    """Contents from the summary of a finished file; None when it has no usable summary."""
    try:
        with open(path, 'rb') as f:
            reader = SeekingReader(f, validate_crcs=True)
            header = reader.get_header()
            summary = reader.get_summary()
            if summary is None or not summary.chunk_indexes or summary.statistics is None:
                return None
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
        """None for a finished file, else what is missing and what was read."""
        if self.complete:
            return None
        c = self.contents
        return (f'{self.path} is unfinished (no summary or footer: its recorder did not '
                f'finish it); read {c.message_count} messages up to byte {c.end_offset} of '
                f'{c.size} ({c.end_reason}); scripts/recover rewrites it as a complete file')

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
