"""Recover a recording whose writer died: ``scripts/recover IN OUT``.

A recorder killed with SIGKILL (or a machine that lost power) leaves an MCAP file without
summary and footer, perhaps with a torn last chunk; ``rosbags`` and the indexed ``mcap``
reader refuse it ("File end magic is invalid"). A file damaged on disk (a bit flipped) may
have a chunk that no longer reads. :func:`recover` reads the input linearly
(:func:`truss_recording.reader.linear_records`) up to its last complete record, skipping
every damaged record (a damaged chunk's messages are lost; every other message is kept) and
naming each in :attr:`RecoverReport.damage`, and writes every message found into a new,
complete file: chunked and indexed, with statistics,
summary and footer, the header, schemas, channels (with their ``offered_qos_profiles``) and
metadata records of the input, and the ``rosbag2`` metadata record rebuilt from what was kept
(topics, counts, time range, QoS, type hashes from the schema texts), as ``mcap recover``
does for rosbag2. A finished file is copied the same way (its statistics recomputed).
"""

from dataclasses import dataclass, field
import os
from typing import Dict, List

from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer
from rosbags.typesys import TypesysError

from truss_recording import mcap_format
from truss_recording.reader import McapContents, McapReadError, check_mcap_file, linear_records

RECOVERED_BY = 'truss-fuzzy-fl recover'
DAMAGE_LISTED = 50          # damaged parts the report lists


@dataclass
class RecoverReport:
    """What :func:`recover` kept and where the input ended."""

    source: str
    output: str
    input_size: int
    end_offset: int              # bytes of the input up to its last complete record
    end_reason: str
    input_complete: bool         # the input had its footer (it was finished)
    kept: int = 0
    kept_by_topic: Dict[str, int] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    damage: List[str] = field(default_factory=list)   # the damaged parts skipped

    def text(self) -> str:
        """Return the report as printed: what was kept, where the input ended, its damage."""
        lines = [f'recovered {self.source} -> {self.output}',
                 f'  kept {self.kept} messages: ' + ', '.join(
                     f'{t} {n}' for t, n in sorted(self.kept_by_topic.items())),
                 f'  input: {self.input_size} bytes, '
                 + ('finished (footer present)' if self.input_complete else
                    f'unfinished: readable up to byte {self.end_offset} '
                    f'({self.input_size - self.end_offset} bytes dropped; {self.end_reason})'),
                 f'  log time {self.start_ns} .. {self.end_ns} '
                 f'({(self.end_ns - self.start_ns) / 1e9:.3f} s)']
        if self.damage:
            lines.append(f'  damaged, skipped ({len(self.damage)}; the messages of a damaged '
                         'chunk are lost):')
            lines += [f'    {d}' for d in self.damage[:DAMAGE_LISTED]]
            if len(self.damage) > DAMAGE_LISTED:
                lines.append(f'    and {len(self.damage) - DAMAGE_LISTED} more')
        return '\n'.join(lines)


def recover(source: str, output: str, chunk_size: int = 1 << 20) -> RecoverReport:
    """Rewrite ``source`` into the complete file ``output`` (which must not exist).

    McapReadError when ``source`` is missing or not MCAP, FileExistsError for ``output``.
    """
    size = check_mcap_file(source)
    if os.path.abspath(source) == os.path.abspath(output):
        raise McapReadError(f'{output}: recover writes a new file, never over its input')
    contents = McapContents(source, size)
    records = linear_records(source, contents)
    stream = open(output, 'xb')
    writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
    schema_ids: Dict[int, int] = {}
    channel_ids: Dict[int, int] = {}
    started = False
    report = RecoverReport(source, output, size, 0, '', False)
    try:
        for record, _, channel in records:
            if not started:
                header = record if isinstance(record, Header) else Header('ros2', '')
                library = f'{header.library} ({RECOVERED_BY})' if header.library \
                    else RECOVERED_BY
                writer.start(profile=header.profile, library=library)
                started = True
                if isinstance(record, Header):
                    continue
            if isinstance(record, Schema):
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding,
                                                               record.data)
            elif isinstance(record, Channel):
                channel_ids[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, schema_ids.get(record.schema_id, 0),
                    dict(record.metadata))
            elif isinstance(record, Message) and record.channel_id in channel_ids:
                writer.add_message(channel_ids[record.channel_id], log_time=record.log_time,
                                   data=record.data, publish_time=record.publish_time,
                                   sequence=record.sequence)
                report.kept += 1
                report.kept_by_topic[channel.topic] = report.kept_by_topic.get(
                    channel.topic, 0) + 1
            elif isinstance(record, Metadata) and record.name != 'rosbag2':
                writer.add_metadata(record.name, dict(record.metadata))
        if not started:
            writer.start(profile='ros2', library=RECOVERED_BY)
        report.input_complete = contents.end_reason == 'footer'
        report.end_offset, report.end_reason = contents.end_offset, contents.end_reason
        report.damage = list(contents.damage)
        report.start_ns, report.end_ns = contents.start_ns, contents.end_ns
        if contents.header is None or contents.header.profile == 'ros2':
            writer.add_metadata('rosbag2', {'serialized_metadata': _rosbag2_metadata(
                os.path.basename(output), contents)})
        writer.finish()
    except BaseException:
        stream.close()
        os.remove(output)          # no half-written output
        raise
    stream.close()
    return report


def _rosbag2_metadata(file_name: str, contents: McapContents) -> str:
    """Return the rosbag2 bag info of what was kept (counts, time range, QoS, type hashes)."""
    topics = []
    for cid, channel in sorted(contents.channels.items()):
        schema = contents.schemas.get(channel.schema_id)
        msgtype = schema.name if schema else ''
        try:
            hash_ = mcap_format.type_hash(msgtype, schema.data.decode()) if schema else ''
        except (TypesysError, UnicodeDecodeError):   # rosbags cannot parse it: leave it empty
            hash_ = ''
        topics.append({'name': channel.topic, 'type': msgtype, 'type_hash': hash_,
                       'qos': mcap_format.offers_from_yaml(
                           channel.metadata.get('offered_qos_profiles', '')),
                       'count': contents.counts.get(cid, 0)})
    return mcap_format.rosbag2_serialized_metadata(file_name, contents.start_ns,
                                                   contents.end_ns, topics)
