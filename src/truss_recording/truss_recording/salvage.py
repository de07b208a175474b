"""Every intact record of an MCAP file that may be cut short or damaged, and the damage.

:mod:`truss_recording.reader` reads a file that is not finished and intact through
:func:`scan`. An MCAP file is a sequence of records, each framed by its opcode (1 byte) and
its length (8 bytes). ``scan`` walks the frames itself rather than through the ``mcap``
library's streaming reader, which gives up at the first bad byte; it parses each record with
the library's record classes and opens each chunk with its CRC checked, so that:

* a record that does not read (a chunk whose CRC or compression fails, a field that does not
  parse) but whose frame holds is skipped, named in :attr:`Scan.damage`, and reading goes
  on at the next record;
* a chunk whose opcode or length byte is damaged is read from its own fields when they hold;
* where the framing is lost, reading resumes at the next chunk that reads intact (a chunk
  carries its CRC, so a match found by searching is a real chunk), and the bytes between
  are named;
* the end of the file inside a record (a killed recorder's torn last chunk) ends the scan,
  as before: :attr:`Scan.end_offset` and :attr:`Scan.end_reason` say where and why.

:func:`intact_summary` returns a finished file's summary only when its footer, end magic and
summary CRC hold, and :func:`damaged_chunks` checks the chunks its index lists, so that a
file is read through its index only when it is intact. No rclpy.
"""

from dataclasses import dataclass, field
import mmap
import struct
from typing import Iterator, List, Optional, Tuple
import zlib

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import breakup_chunk, get_chunk_data_stream
from mcap.summary import Summary

MCAP_MAGIC = b'\x89MCAP0\r\n'
MAGIC_SIZE = len(MCAP_MAGIC)
FRAME = 9                      # opcode (1 byte) and length (8 bytes) before every record
FOOTER_SIZE = FRAME + 20       # summary start, summary offset start, summary CRC
_CHUNK_FIELDS = struct.Struct('<QQQII')   # start, end time, uncompressed size, CRC, len(comp)
COMPRESSIONS = ('', 'zstd', 'lz4')
HEADER_PEEK = 4096             # bytes enough for the magic and a header record
MAX_UNCOMPRESSED = 1 << 32     # a chunk that claims more is damaged (the recorder's max: 1 GiB)
_READERS = {Opcode.ATTACHMENT: Attachment.read, Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
            Opcode.CHANNEL: Channel.read, Opcode.CHUNK_INDEX: ChunkIndex.read,
            Opcode.DATA_END: DataEnd.read, Opcode.FOOTER: Footer.read,
            Opcode.HEADER: Header.read, Opcode.MESSAGE_INDEX: MessageIndex.read,
            Opcode.METADATA: Metadata.read, Opcode.METADATA_INDEX: MetadataIndex.read,
            Opcode.SCHEMA: Schema.read, Opcode.STATISTICS: Statistics.read,
            Opcode.SUMMARY_OFFSET: SummaryOffset.read}
KNOWN_OPCODES = frozenset(_READERS) | {Opcode.CHUNK, Opcode.MESSAGE}


@dataclass
class Scan:
    """What :func:`scan` found besides the records: where reading ended, why, the damage.

    ``end_offset``: the end of the last intact record; ``end_reason``: ``'footer'`` when
    the footer was reached, else why reading stopped; ``damage``: one line per damaged part
    that was skipped (``'byte N: ...'``), in file order.
    """

    end_offset: int = 0
    end_reason: str = ''
    damage: List[str] = field(default_factory=list)


class _Body:
    """A record's bytes as a stream for mcap's record parsers: a read past the end fails."""

    def __init__(self, data: bytes):
        self.data = data
        self.pos = 0

    def read(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise EndOfFile()
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out


def _parse(opcode: int, body: bytes) -> Tuple[McapRecord, bool]:
    """Parse a record body other than a chunk; raise on anything that does not read.

    Returns the record and whether it filled its body (bytes left over are allowed: fields
    of a later MCAP version).
    """
    source = _Body(body)
    stream = ReadDataStream(source)
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, len(body)), True
    return _READERS[opcode](stream), source.pos == len(body)


def chunk_at(buf, pos: int, size: int, trust_frame: bool = True,
             open_records: bool = True) -> Optional[Tuple[Chunk, List[McapRecord], int]]:
    """Return the chunk at byte ``pos`` when it reads intact, else None.

    Parameters
    ----------
    buf : bytes-like
        The whole file (an mmap).
    pos : int
        Where the chunk's frame starts.
    size : int
        The file's size in bytes.
    trust_frame : bool
        Require the frame's opcode to be a chunk's and its length to be that of the fields
        (a chunk's data is its last field: the writers leave no bytes after it); False reads
        the fields whatever the frame says (a damaged opcode or length byte).
    open_records : bool
        Also parse the records inside; False only decompresses and checks the CRC.

    Returns
    -------
    tuple or None
        (chunk, its records, the byte after it): its fields consistent, its data
        decompressed and its CRC matching (when it has one) and, with ``open_records``, every
        record inside parsed.
    """
    fields = pos + FRAME
    if fields + _CHUNK_FIELDS.size > size:
        return None
    start, end, usize, crc, clen = _CHUNK_FIELDS.unpack_from(buf, fields)
    name_end = fields + _CHUNK_FIELDS.size + clen
    if clen > 8 or usize > MAX_UNCOMPRESSED or name_end + 8 > size:
        return None
    compression = bytes(buf[name_end - clen:name_end]).decode('ascii', 'replace')
    (data_length,) = struct.unpack_from('<Q', buf, name_end)
    record_end = name_end + 8 + data_length
    if compression not in COMPRESSIONS or record_end > size:
        return None
    if trust_frame:
        opcode, length = struct.unpack_from('<BQ', buf, pos)
        if opcode != Opcode.CHUNK or fields + length != record_end:
            return None
    chunk = Chunk(compression=compression, data=bytes(buf[name_end + 8:name_end + 8 +
                                                          data_length]),
                  message_end_time=end, message_start_time=start, uncompressed_crc=crc,
                  uncompressed_size=usize)
    try:    # the decompressors raise errors of their own (zstandard.ZstdError, lz4's ...)
        if open_records:
            records = breakup_chunk(chunk, validate_crc=True)
        else:
            get_chunk_data_stream(chunk, validate_crc=True)
            records = []
    except Exception:          # noqa: BLE001 - any failure to open damaged bytes is damage
        return None
    if crc == 0 and not trust_frame and not records:
        return None            # nothing proves it is a chunk
    return chunk, records, record_end


def _frame_at(buf, pos: int, size: int) -> bool:
    """Return whether a plausible record frame starts at ``pos`` (or the file ends there)."""
    if pos == size:
        return True
    if pos + FRAME > size:
        return False
    opcode, length = struct.unpack_from('<BQ', buf, pos)
    return opcode in KNOWN_OPCODES and pos + FRAME + length <= size


def _next_chunk(buf, pos: int, size: int) -> Optional[int]:
    """Return the offset of the first chunk after byte ``pos`` that reads intact, or None."""
    at = pos
    while True:
        at = buf.find(bytes([Opcode.CHUNK]), at + 1)
        if at < 0:
            return None
        found = chunk_at(buf, at, size, open_records=False)
        if found is not None and (found[0].uncompressed_crc != 0
                                  or chunk_at(buf, at, size) is not None):
            return at


def header_follows(start: bytes) -> bool:
    """Return whether a header record follows the 8 bytes of the magic in ``start``.

    ``start``: the first :data:`HEADER_PEEK` bytes of a file (fewer if it is shorter). So a
    file whose magic is damaged is still known as MCAP.
    """
    if len(start) < MAGIC_SIZE + FRAME:
        return False
    opcode, length = struct.unpack_from('<BQ', start, MAGIC_SIZE)
    end = MAGIC_SIZE + FRAME + length
    if opcode != Opcode.HEADER or end > len(start):
        return False
    try:
        _, filled = _parse(opcode, start[MAGIC_SIZE + FRAME:end])
    except Exception:        # noqa: BLE001 - the parsers fail in many ways
        return False
    return filled


def _name(opcode: int) -> str:
    try:
        return f'{Opcode(opcode).name.lower()} record'
    except ValueError:
        return f'record of unknown opcode 0x{opcode:02x}'


def _summary_damage(buf, footer_at: int, footer: Footer) -> List[str]:
    """Return what is wrong with the summary section the footer at ``footer_at`` points to.

    ``[]`` when it holds (its CRC matches, or it has none) or the file has no summary.
    """
    start = footer.summary_start
    if start == 0:
        return []
    if not MAGIC_SIZE < start <= footer_at:
        return [f'byte {footer_at}: the footer is damaged (it puts the summary at byte {start})']
    crc_end = footer_at + FRAME + 16         # the CRC covers the footer up to its CRC field
    if footer.summary_crc != 0 and zlib.crc32(memoryview(buf)[start:crc_end]) != \
            footer.summary_crc:
        return [f'bytes {start}..{crc_end}: the summary section or the footer is damaged (its '
                'CRC does not match): the file is read without its index']
    return []


def scan(path: str, result: Scan) -> Iterator[Tuple[int, McapRecord, List[McapRecord]]]:
    """Yield every intact record of the MCAP file at ``path``, in file order.

    Parameters
    ----------
    path : str
        The file; it starts with the MCAP magic (:func:`truss_recording.reader.check_mcap_file`).
    result : Scan
        Filled as the scan goes: the damage, and at the end where and why reading stopped.

    Yields
    ------
    tuple
        (offset, record, records inside): the records of a chunk, parsed with its CRC
        checked; ``[]`` for every other record. The scan ends after the footer.
    """
    with open(path, 'rb') as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
        size = len(buf)
        pos = last = result.end_offset = MAGIC_SIZE
        if bytes(buf[:MAGIC_SIZE]) != MCAP_MAGIC:
            result.damage.append('byte 0: the start magic is damaged')
        while True:
            if pos == size:
                result.end_reason = 'the file ends after a complete record, without footer'
                return
            if pos + FRAME > size:
                result.end_reason = (f'the file ends inside the record at byte {pos} '
                                     f'({size - pos} bytes of it)')
                return
            opcode, length = struct.unpack_from('<BQ', buf, pos)
            end = pos + FRAME + length
            record, inner, problem = None, [], ''
            if opcode == Opcode.CHUNK:
                found = chunk_at(buf, pos, size)
                if found is not None:
                    record, inner, end = found
                else:
                    problem = 'a chunk that does not read (CRC, compression or fields)'
            elif opcode in KNOWN_OPCODES and end <= size:
                try:
                    record, filled = _parse(opcode, bytes(buf[pos + FRAME:end]))
                except Exception:   # noqa: BLE001 - the parsers fail in many ways
                    problem = f'a {_name(opcode)} that does not parse'
                else:       # a chunk whose opcode is damaged may parse, with bytes left
                    if not filled and chunk_at(buf, pos, size, False) is not None:
                        record, problem = None, f'a {_name(opcode)}'
            elif opcode in KNOWN_OPCODES:
                problem = f'a {_name(opcode)} longer than the rest of the file'
            else:
                problem = f'a {_name(opcode)}'
            if record is None:
                repaired = chunk_at(buf, pos, size, trust_frame=False)
                if repaired is not None:     # a chunk with a damaged opcode or length byte
                    record, inner, end = repaired
                    result.damage.append(f'byte {pos}: the frame of a chunk is damaged; '
                                         'its contents read intact')
            if record is not None:
                last = pos
                result.end_offset = end
                yield pos, record, inner
                if isinstance(record, Footer):
                    result.end_reason = 'footer'
                    result.damage += _summary_damage(buf, pos, record)
                    if bytes(buf[end:end + MAGIC_SIZE]) != MCAP_MAGIC:
                        result.damage.append(f'byte {end}: the end magic is damaged')
                    return
                pos = end
                continue
            if end <= size and _frame_at(buf, end, size):    # the framing holds
                result.damage.append(f'byte {pos}: {problem} ({FRAME + length} bytes), '
                                     'skipped')
                pos = end
                continue
            # the framing is lost: the last record read may have had a damaged length, so the
            # next chunk is searched from its start on
            resume = _next_chunk(buf, last, size)
            if resume is None:
                result.end_reason = (
                    f'the file ends inside the record at byte {pos} ({size - pos} bytes of it)'
                    if end > size else f'a damaged record at byte {pos}: {problem}')
                return
            result.damage.append(f'byte {pos}: {problem}; the framing is lost there: reading '
                                 f'resumed at the chunk at byte {resume}')
            pos = resume


def intact_summary(path: str) -> Optional[Summary]:
    """Return the summary of a finished file whose footer, end magic and summary CRC hold.

    Parameters
    ----------
    path : str
        An MCAP file.

    Returns
    -------
    mcap.summary.Summary or None
        None when the file has no summary, or its end magic, footer or summary section is
        damaged (the footer's summary CRC, when it has one, does not match).
    """
    with open(path, 'rb') as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
        size = len(buf)
        footer_at = size - MAGIC_SIZE - FOOTER_SIZE
        if footer_at < 2 * MAGIC_SIZE or bytes(buf[size - MAGIC_SIZE:]) != MCAP_MAGIC:
            return None
        opcode, length, start, _, crc = struct.unpack_from('<BQQQI', buf, footer_at)
        if opcode != Opcode.FOOTER or length != FOOTER_SIZE - FRAME or \
                not MAGIC_SIZE < start <= footer_at:
            return None
        if crc != 0 and zlib.crc32(memoryview(buf)[start:size - MAGIC_SIZE - 4]) != crc:
            return None
        summary = Summary()
        pos = start
        while pos < footer_at:
            opcode, length = struct.unpack_from('<BQ', buf, pos)
            end = pos + FRAME + length
            if opcode not in _READERS or end > footer_at:
                return None
            try:
                record, _ = _parse(opcode, bytes(buf[pos + FRAME:end]))
            except Exception:          # noqa: BLE001 - the parsers fail in many ways
                return None
            if isinstance(record, Statistics):
                summary.statistics = record
            elif isinstance(record, Schema):
                summary.schemas[record.id] = record
            elif isinstance(record, Channel):
                summary.channels[record.id] = record
            elif isinstance(record, ChunkIndex):
                summary.chunk_indexes.append(record)
            elif isinstance(record, MetadataIndex):
                summary.metadata_indexes.append(record)
            elif isinstance(record, AttachmentIndex):
                summary.attachment_indexes.append(record)
            pos = end
        return summary


def damaged_chunks(path: str, summary: Summary) -> List[str]:
    """Return what is damaged among the chunks ``summary`` indexes (``[]``: every one reads).

    Each chunk is decompressed and its CRC checked (its records are not parsed).
    """
    damage = []
    with open(path, 'rb') as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
        size = len(buf)
        for index in summary.chunk_indexes:
            at = index.chunk_start_offset
            found = chunk_at(buf, at, size, open_records=False) if at < size else None
            if found is None or found[2] != at + index.chunk_length:
                damage.append(f'byte {at}: the chunk its index lists does not read')
        return damage
