"""One file of a recording: ``mcap``'s Writer over an unbuffered file that keeps whole records.

:class:`McapPart` is both the file the ``mcap`` library's ``Writer`` writes to and what the
recorder calls. The Writer builds the records (chunks, compression, message indexes); every
write goes straight to the kernel (``os.write``, no buffer in the process: a chunk is in the
file as soon as it is complete), and the part notes where each record that reached the file
begins and ends, and what it holds.

A write that fails ends the file at once and cleanly: it is cut back to the end of its last
complete record (``ftruncate``, which also frees the space of a torn one) and, where the room
is there, finished from what the part noted: the metadata it is given (the ``rosbag2``
record), the statistics, summary, indexes and footer of a complete file (the Writer cannot
finish it: its state counts records that never reached the file). Where even that does not
fit, the file stays cut after its last complete record: an unfinished file that every reader
reads and ``recover`` completes. Either way every message in it is intact; lost are the
messages of the open chunk (``pending``). The error is raised as :class:`PartWriteError`.
No rclpy here.
"""

import os
import struct
from typing import Callable, Dict, List, Optional, Tuple
import zlib

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer

COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
               'none': CompressionType.NONE}
_PREFIX = struct.Struct('<BQ')         # every record: opcode, length of what follows
_CHUNK_HEAD = struct.Struct('<QQQI')   # message start and end time, uncompressed size, crc
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')


class PartWriteError(OSError):
    """A write to one file failed; the file was ended (:attr:`finished`: with its summary)."""

    def __init__(self, path: str, error: OSError, lost: int, finished: bool):
        super().__init__(error.errno, error.strerror or str(error))
        self.path = path
        self.lost = lost
        self.finished = finished


class McapPart:
    """One MCAP file of a recording: mcap's Writer over this unbuffered, journaled file.

    ``schemas``, ``channels``, ``counts`` (messages per channel), ``start_ns``/``end_ns``
    and the chunk and metadata indexes describe what reached the file, record by record;
    what mcap's Writer still holds in its open chunk is ``pending``. ``end_metadata(part)``
    gives the metadata records to add when the file is finished (the ``rosbag2`` record).
    Every method raises :class:`PartWriteError` once a write failed, the file then ended.
    """

    def __init__(self, path: str, chunk_size: int, compression: str, library: str,
                 end_metadata: Callable[['McapPart'], List[Tuple[str, Dict[str, str]]]]):
        self.path = path
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
        self.end_metadata = end_metadata
        self.offset = 0           # bytes handed to the file (the Writer's tell())
        self.committed = 0        # end of the last complete record in the file
        self.schemas: Dict[int, Schema] = {}
        self.channels: Dict[int, Channel] = {}
        self.counts: Dict[int, int] = {}
        self.start_ns: Optional[int] = None
        self.end_ns: Optional[int] = None
        self.first_ns: Optional[int] = None      # of the first message given, on disk or not
        self.chunk_indexes: List[ChunkIndex] = []
        self.indexed = set()      # channels of the last chunk, each with a message index
        self.metadata_indexes: List[MetadataIndex] = []
        self.pending_schemas: List[Schema] = []
        self.pending_channels: List[Channel] = []
        self.pending_counts: Dict[int, int] = {}
        self.pending = 0          # messages in the open chunk
        self.error: Optional[PartWriteError] = None
        self.writer = Writer(self, chunk_size=chunk_size, compression=COMPRESSION[compression])
        self._call(self.writer.start, profile='ros2', library=library)

    # ------------------------------------------------------------ the stream under Writer
    def write(self, data) -> int:
        """Write ``data`` (whole records, or the magic) to the file; OSError as the kernel's."""
        view = memoryview(data).cast('B')
        done = 0
        try:
            while done < len(view):
                done += os.write(self.fd, view[done:])
        finally:
            self._journal(view, done)
        return done

    def tell(self) -> int:
        """Bytes handed to the file so far."""
        return self.offset

    def flush(self) -> None:
        """Nothing to do: every write went to the kernel."""

    def _journal(self, view: memoryview, done: int) -> None:
        """Note the records of ``view`` whose every byte reached the file (``done`` bytes)."""
        base, pos = self.offset, 0
        self.offset += done
        if base == 0 and bytes(view[:len(MCAP0_MAGIC)]) == MCAP0_MAGIC:
            pos = len(MCAP0_MAGIC) if done >= len(MCAP0_MAGIC) else 0
        while pos + _PREFIX.size <= done:
            opcode, length = _PREFIX.unpack_from(view, pos)
            end = pos + _PREFIX.size + length
            if end > done:
                break
            self._note(opcode, view[pos + _PREFIX.size:end], base + pos, end - pos)
            pos = end
        if pos:
            self.committed = base + pos

    def _note(self, opcode: int, body: memoryview, offset: int, length: int) -> None:
        if opcode == Opcode.CHUNK:
            start, end, uncompressed, _ = _CHUNK_HEAD.unpack_from(body, 0)
            name_length = _U32.unpack_from(body, _CHUNK_HEAD.size)[0]
            name_end = _CHUNK_HEAD.size + 4 + name_length
            self.chunk_indexes.append(ChunkIndex(
                message_start_time=start, message_end_time=end, chunk_start_offset=offset,
                chunk_length=length, message_index_offsets={}, message_index_length=0,
                compression=bytes(body[_CHUNK_HEAD.size + 4:name_end]).decode(),
                compressed_size=_U64.unpack_from(body, name_end)[0],
                uncompressed_size=uncompressed))
            self.schemas.update((s.id, s) for s in self.pending_schemas)
            self.channels.update((c.id, c) for c in self.pending_channels)
            for cid, n in self.pending_counts.items():
                self.counts[cid] = self.counts.get(cid, 0) + n
            self.indexed = set(self.pending_counts)   # a message index follows per channel
            self.start_ns = start if self.start_ns is None else min(start, self.start_ns)
            self.end_ns = end if self.end_ns is None else max(end, self.end_ns)
            self.pending_schemas, self.pending_channels, self.pending_counts = [], [], {}
            self.pending = 0
        elif opcode == Opcode.MESSAGE_INDEX and self.chunk_indexes:
            index = self.chunk_indexes[-1]
            index.message_index_offsets[_U16.unpack_from(body, 0)[0]] = offset
            index.message_index_length = (offset + length
                                          - min(index.message_index_offsets.values()))
        elif opcode == Opcode.METADATA:
            name_length = _U32.unpack_from(body, 0)[0]
            self.metadata_indexes.append(MetadataIndex(
                offset=offset, length=length, name=bytes(body[4:4 + name_length]).decode()))

    # ------------------------------------------------------------ what the recorder calls
    @property
    def written(self) -> int:
        """Messages in the file."""
        return sum(self.counts.values())

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Register a schema (in the open chunk); return its id."""
        schema = Schema(id=len(self.schemas) + len(self.pending_schemas) + 1, name=name,
                        encoding=encoding, data=data)
        self.pending_schemas.append(schema)       # before: a chunk written now holds it
        return self._call(self.writer.register_schema, name, encoding, data)

    def register_channel(self, topic: str, encoding: str, schema_id: int,
                         metadata: Dict[str, str]) -> int:
        """Register a channel (in the open chunk); return its id."""
        self.pending_channels.append(Channel(
            id=len(self.channels) + len(self.pending_channels) + 1, topic=topic,
            message_encoding=encoding, schema_id=schema_id, metadata=metadata))
        return self._call(self.writer.register_channel, topic, encoding, schema_id, metadata)

    def add_message(self, channel: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int) -> None:
        """Add a message to the open chunk (a full chunk is written)."""
        self.pending_counts[channel] = self.pending_counts.get(channel, 0) + 1
        self.pending += 1
        if self.first_ns is None:
            self.first_ns = log_time
        self._call(self.writer.add_message, channel, log_time=log_time, data=data,
                   publish_time=publish_time, sequence=sequence)

    def add_metadata(self, name: str, data: Dict[str, str]) -> None:
        """Write a metadata record."""
        self._call(self.writer.add_metadata, name, data)

    def write_open_chunk(self) -> None:
        """Write the open chunk (if it holds a message), as ``flush_period`` wants."""
        self._call(self.writer.flush)

    def finish(self) -> None:
        """Write the open chunk, then the end of the file (metadata, summary, footer); close.

        PartWriteError when it does not fit (the file then ends after its last record).
        """
        self.write_open_chunk()
        error = self._end(self.end_metadata(self))
        if error is not None:
            raise self._failed(error)

    def _call(self, method, *args, **kwargs):
        if self.error is not None:
            raise self.error
        try:
            return method(*args, **kwargs)
        except OSError as exc:
            raise self._failed(exc, self._end(self.end_metadata(self)) is None) from None

    def _failed(self, error: OSError, finished: bool = False) -> PartWriteError:
        self.error = PartWriteError(self.path, error, self.pending, finished)
        return self.error

    # ------------------------------------------------------------ the end of the file
    def _end(self, metadata: List[Tuple[str, Dict[str, str]]]) -> Optional[OSError]:
        """Finish the file after its last complete record, with ``metadata`` if it fits.

        Returns None when the file got its summary and footer, else the error of the last
        try (the file is then cut after its last complete record). The file is closed.
        """
        error = None
        last = self.chunk_indexes[-1] if self.chunk_indexes else None
        if last is not None and set(last.message_index_offsets) != self.indexed:
            last.message_index_offsets, last.message_index_length = {}, 0   # cut: none
        tries = (metadata, []) if metadata else ([],)
        if self.committed <= len(MCAP0_MAGIC):
            tries = ()                    # not even the header reached the file
        try:
            for extra in tries:
                try:
                    os.ftruncate(self.fd, self.committed)
                    tail = self._tail(extra)
                    done = 0
                    while done < len(tail):
                        done += os.pwrite(self.fd, tail[done:], self.committed + done)
                    return None
                except OSError as exc:
                    error = exc
            os.ftruncate(self.fd, self.committed)
        except OSError as exc:          # cannot even cut it: readers stop at the torn record
            error = exc
        finally:
            os.close(self.fd)
        return error

    def _tail(self, metadata: List[Tuple[str, Dict[str, str]]]) -> bytes:
        """Metadata, DataEnd, summary, summary offsets, footer and magic, as Writer.finish."""
        out = RecordBuilder()
        indexes = list(self.metadata_indexes)
        for name, data in metadata:
            start = out.count
            Metadata(name=name, metadata=data).write(out)
            indexes.append(MetadataIndex(offset=self.committed + start,
                                         length=out.count - start, name=name))
        DataEnd(data_section_crc=0).write(out)
        summary_start = self.committed + out.count
        summary = RecordBuilder()
        offsets = []
        statistics = Statistics(
            message_count=self.written, schema_count=len(self.schemas),
            channel_count=len(self.channels), attachment_count=0,
            metadata_count=len(indexes), chunk_count=len(self.chunk_indexes),
            message_start_time=self.start_ns or 0, message_end_time=self.end_ns or 0,
            channel_message_counts=dict(self.counts))
        for opcode, records in ((Opcode.SCHEMA, self.schemas.values()),
                                (Opcode.CHANNEL, self.channels.values()),
                                (Opcode.STATISTICS, [statistics]),
                                (Opcode.CHUNK_INDEX, self.chunk_indexes),
                                (Opcode.ATTACHMENT_INDEX, []),
                                (Opcode.METADATA_INDEX, indexes)):
            group_start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode,
                                         group_start=summary_start + group_start,
                                         group_length=summary.count - group_start))
        summary_offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(struct.pack('<BQQQ', Opcode.FOOTER, 20, summary_start,
                                     summary_offset_start), zlib.crc32(data))
        end = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
               summary_crc=crc).write(end)
        return out.end() + data + end.end() + MCAP0_MAGIC
