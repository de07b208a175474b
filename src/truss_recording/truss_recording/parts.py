"""A recording split into several files, read as one: :func:`open_mcap`.

With ``max_file_size`` or ``max_file_duration`` (as ``ros2 bag record --max-bag-size`` /
``--max-bag-duration``) the recorder ends a file and goes on in the next one: the first keeps
the name it was given (``run.mcap``), the next ones add ``_1``, ``_2`` ... before the
extension (``run_1.mcap``, :func:`part_path`). Every file the recorder writes carries the
metadata record ``recording`` (:data:`PART_METADATA`): the recording's id, the file's index
(``part``) and the name of the first file. :func:`open_mcap` of the first file finds the
next ones by name and takes each whose record has the same id and the next index (files
renamed together still read as one; two recordings that merely share a name stem are never
mixed); it returns the first file's
:class:`~truss_recording.reader.McapFile` when there is nothing more, else a :class:`McapRun`
that reads the files as one. A later file opened by its own name is read alone.
No rclpy here.
"""

import heapq
import os
from typing import Dict, Iterable, Iterator, List, Optional, Tuple

from mcap.records import Channel, Schema

from truss_recording.reader import McapContents, McapFile, MessageTuple

PART_METADATA = 'recording'     # metadata record of every file: id, part, first_file


def part_path(first: str, index: int) -> str:
    """Return the name of file ``index`` of the recording whose first file is ``first``.

    ``part_path('run.mcap', 0)`` is ``'run.mcap'``, ``part_path('run.mcap', 2)`` is
    ``'run_2.mcap'``.
    """
    if index == 0:
        return first
    root, ext = os.path.splitext(first)
    return f'{root}_{index}{ext}'


def part_record(recording_id: str, index: int, first: str) -> Dict[str, str]:
    """Return the ``recording`` metadata of file ``index`` of recording ``recording_id``."""
    return {'id': recording_id, 'part': str(index), 'first_file': os.path.basename(first)}


def open_mcap(path: str) -> McapFile:
    """Open a recording for reading: the file at ``path`` and the files that continue it.

    Returns
    -------
    McapFile
        The file itself when no other file continues it, else a :class:`McapRun` of them all.

    Raises
    ------
    McapReadError
        A ValueError, when ``path`` is missing or not MCAP.
    """
    first = McapFile(path)
    record = first.metadata.get(PART_METADATA, {})
    if record.get('part') != '0':
        return first
    files = [first]
    while os.path.exists(part_path(path, len(files))):
        try:
            candidate = McapFile(part_path(path, len(files)))
        except ValueError:          # not MCAP: not a file of this recording
            break
        found = candidate.metadata.get(PART_METADATA, {})
        if (found.get('id'), found.get('part')) != (record.get('id'), str(len(files))):
            break
        files.append(candidate)
    return first if len(files) == 1 else McapRun(files)


class McapRun(McapFile):
    """Several files of one recording, read as one (the interface of ``McapFile``).

    Channels are merged by topic and schemas by content, with ids of their own; the messages
    come in log-time order across files (as rosbag2 reads a split bag), each with the merged
    channel and schema (``message.channel_id`` stays that of its own file). The metadata are
    the first file's, with the records only later files carry (e.g. run parameters read
    after a split). ``paths`` lists the files, ``parts`` their ``McapFile``.
    """

    def __init__(self, parts: List[McapFile]):
        self.parts = parts
        self.paths = [p.path for p in parts]
        self.path = self.paths[0]
        contents = McapContents(self.path, sum(p.contents.size for p in parts),
                                parts[0].contents.header)
        schema_ids: Dict[Tuple[str, str, bytes], int] = {}
        topic_ids: Dict[str, int] = {}
        self._merged: List[Dict[int, Tuple[Optional[Schema], Channel]]] = []
        for part in parts:
            c = part.contents
            merged = {}
            for cid, channel in c.channels.items():
                schema = c.schemas.get(channel.schema_id)
                if schema is not None:
                    key = (schema.name, schema.encoding, bytes(schema.data))
                    if key not in schema_ids:
                        schema_ids[key] = len(schema_ids) + 1
                        contents.schemas[schema_ids[key]] = Schema(
                            id=schema_ids[key], name=schema.name, encoding=schema.encoding,
                            data=schema.data)
                    schema = contents.schemas[schema_ids[key]]
                if channel.topic not in topic_ids:
                    topic_ids[channel.topic] = len(topic_ids) + 1
                    contents.channels[topic_ids[channel.topic]] = Channel(
                        id=topic_ids[channel.topic], topic=channel.topic,
                        message_encoding=channel.message_encoding,
                        schema_id=schema.id if schema is not None else 0,
                        metadata=dict(channel.metadata))
                uid = topic_ids[channel.topic]
                merged[cid] = (schema, contents.channels[uid])
                contents.counts[uid] = contents.counts.get(uid, 0) + c.counts.get(cid, 0)
            self._merged.append(merged)
            for name, record in c.metadata.items():
                contents.metadata.setdefault(name, record)
            contents.chunks += c.chunks
        contents.complete = all(p.complete for p in parts)
        last = parts[-1].contents
        contents.end_offset, contents.end_reason = last.end_offset, last.end_reason
        timed = [p.contents for p in parts if p.contents.message_count]
        if timed:
            contents.summary_range = (min(c.start_ns for c in timed),
                                      max(c.end_ns for c in timed))
        self.contents = contents

    def channel_time_ranges(self) -> Tuple[Dict[int, int], Dict[int, int]]:
        """Return the first and the last log time (ns) of each merged channel, by its id."""
        first: Dict[int, int] = {}
        last: Dict[int, int] = {}
        for part, merged in zip(self.parts, self._merged):
            part_first, part_last = part.channel_time_ranges()
            for cid, t in part_first.items():
                uid = merged[cid][1].id
                first[uid] = min(t, first.get(uid, t))
            for cid, t in part_last.items():
                uid = merged[cid][1].id
                last[uid] = max(t, last.get(uid, t))
        return first, last

    def unfinished_warning(self) -> Optional[str]:
        """None when every file was finished, else what each unfinished one lacks."""
        warnings = [p.unfinished_warning() for p in self.parts if not p.complete]
        return '; '.join(warnings) if warnings else None

    def messages(self, topics: Optional[Iterable[str]] = None, start_ns: Optional[int] = None,
                 log_time_order: bool = True) -> Iterator[MessageTuple]:
        """Yield (schema, channel, message) of ``topics`` from ``start_ns`` on, every file."""
        wanted = None if topics is None else list(topics)

        def of_part(index: int) -> Iterator[MessageTuple]:
            merged = self._merged[index]
            for _, channel, message in self.parts[index].messages(wanted, start_ns,
                                                                   log_time_order):
                schema, run_channel = merged[channel.id]
                yield schema, run_channel, message

        streams = [of_part(i) for i in range(len(self.parts))]
        if log_time_order:
            yield from heapq.merge(*streams, key=lambda item: item[2].log_time)
        else:
            for stream in streams:
                yield from stream
