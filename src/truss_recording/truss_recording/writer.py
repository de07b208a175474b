"""The recorder's writer: a recording in one MCAP file, or split into several.

:class:`RecordingWriter` writes what rosbag2 writes (:mod:`truss_recording.mcap_format`):
``ros2msg`` schemas, ``cdr`` channels with their ``offered_qos_profiles``, the messages, and
at the end of each file a ``rosbag2`` record of what that file holds. With ``max_file_size``
(bytes) or ``max_file_duration`` (ns of log time), as ``ros2 bag record --max-bag-size`` /
``--max-bag-duration``, it ends a file and goes on in the next (:mod:`truss_recording.parts`
names them and reads them as one): after the chunk that took a file to ``max_file_size``
(so a file exceeds it by at most one chunk and its summary), and before the message that
would make a file longer than ``max_file_duration``. Every file starts with its
``recording`` record (the recording's id, its index) and the metadata given so far
(:meth:`RecordingWriter.add_metadata`: the run parameters, ...), so each reads on its own.

Each file is an :class:`~truss_recording.part_writer.McapPart`: a write error ends it cleanly,
losing at most its open chunk, and ends the recording: :class:`RecordingWriteError` says
what failed, what was written and what was lost; the files before are complete.
No rclpy here.
"""

from dataclasses import dataclass
import errno
import os
from typing import Dict, List, Sequence, Tuple
import uuid

from rosbags.rosbag2.metadata import Qos

from truss_recording import mcap_format
from truss_recording.part_writer import McapPart, PartWriteError
from truss_recording.parts import PART_METADATA, part_path, part_record

LIBRARY = 'truss-fuzzy-fl mcap_recorder'


class RecordingWriteError(OSError):
    """The recording ended on a write error; ``errno`` and ``strerror`` are the write's.

    ``path``: the file that failed; ``files``: every file of the recording; ``written``:
    the messages in them; ``lost``: those received since the last chunk was written;
    ``finished``: the failed file got its summary and footer (else it ends after its last
    complete record; a next file that could not be created is not in ``files``).
    """

    def __init__(self, path: str, error: OSError, files: Sequence[str], written: int,
                 lost: int, finished: bool):
        super().__init__(error.errno, error.strerror or str(error))
        self.path = path
        self.files = list(files)
        self.written = written
        self.lost = lost
        self.finished = finished

    def report(self) -> str:
        """Say what failed, what the recording holds and what was lost, for people."""
        name = errno.errorcode.get(self.errno, str(self.errno))
        if self.path not in self.files:
            state = 'not created'
        elif self.finished:
            state = 'finished (summary and footer)'
        else:
            state = ('cut after its last complete record, without summary (scripts/recover '
                     'completes it)')
        return (f'cannot write {self.path}: {self.strerror} ({name}); the recording ended '
                f'with {self.written} messages written to {", ".join(self.files)} and '
                f'{self.lost} lost (received since the last complete chunk); {self.path} is '
                f'{state}')

    def record(self) -> Dict:
        """Return the same as a dict (for a status file)."""
        return {'file': self.path, 'errno': errno.errorcode.get(self.errno, self.errno),
                'error': self.strerror, 'files': self.files, 'messages_written': self.written,
                'messages_lost': self.lost, 'finished': self.finished}


@dataclass
class TopicSpec:
    """One recorded topic: what its channel and its line in the ``rosbag2`` record need."""

    topic: str
    msgtype: str
    schema_text: str
    offered: List[Qos]
    type_hash: str


class RecordingWriter:
    """A recording in one or more MCAP files (see the module docstring).

    Raises OSError when the first file cannot be created (FileExistsError if it exists);
    after that, every method raises :class:`RecordingWriteError` once a write failed.
    """

    def __init__(self, path: str, chunk_size: int = 1 << 20, compression: str = 'zstd',
                 max_file_size: int = 0, max_file_duration: int = 0):
        self.first = path
        self.chunk_size = chunk_size
        self.compression = compression
        self.max_file_size = max_file_size
        self.max_file_duration = max_file_duration
        self.id = uuid.uuid4().hex
        self.parts: List[McapPart] = []
        self.topics: List[TopicSpec] = []
        self.metadata: List[Tuple[str, Dict[str, str]]] = []
        self.error = None
        self._guard(self._open, path)

    @property
    def files(self) -> List[str]:
        """The files of the recording, the first one first."""
        return [p.path for p in self.parts]

    @property
    def written(self) -> int:
        """Messages in the files (those of the open chunk not counted)."""
        return sum(p.written for p in self.parts)

    @property
    def size(self) -> int:
        """Bytes of the file being written."""
        return self.parts[-1].offset

    @property
    def part(self) -> McapPart:
        """The file being written."""
        return self.parts[-1]

    def _open(self, path: str) -> None:
        part = McapPart(path, self.chunk_size, self.compression, LIBRARY, self._rosbag2_record)
        self.parts.append(part)
        self.channel_ids: Dict[int, int] = {}     # topic key -> channel id in this file
        self.schema_ids: Dict[str, int] = {}      # message type -> schema id in this file
        part.add_metadata(PART_METADATA, part_record(self.id, len(self.parts) - 1, self.first))
        for name, data in self.metadata:
            part.add_metadata(name, data)

    def _guard(self, method, *args):
        if self.error is not None:
            raise self.error
        try:
            return method(*args)
        except PartWriteError as exc:
            self.error = RecordingWriteError(exc.path, exc, self.files, self.written,
                                             exc.lost, exc.finished)
        except OSError as exc:              # a file cannot be created
            if not self.parts:
                raise                       # the first: the recording never started
            self.error = RecordingWriteError(exc.filename or self.first, exc, self.files,
                                             self.written, 0, True)
        raise self.error

    def add_topic(self, topic: str, msgtype: str, schema_text: str, offered: List[Qos],
                  type_hash: str) -> int:
        """Declare a topic to record; return its key for :meth:`add_message`."""
        self.topics.append(TopicSpec(topic, msgtype, schema_text, offered, type_hash))
        return len(self.topics) - 1

    def add_metadata(self, name: str, data: Dict[str, str]) -> None:
        """Write a metadata record now and at the start of every later file."""
        self.metadata.append((name, data))
        self._guard(self.part.add_metadata, name, data)

    def add_message(self, key: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int) -> None:
        """Record a message of topic ``key``; log and publish time in ns."""
        self._guard(self._add_message, key, log_time, data, publish_time, sequence)

    def _add_message(self, key, log_time, data, publish_time, sequence) -> None:
        limit = self.max_file_duration
        if limit and self.part.first_ns is not None and log_time - self.part.first_ns >= limit:
            self._next_file()
        self.part.add_message(self._channel(key), log_time, data, publish_time, sequence)
        if self.max_file_size and self.part.offset >= self.max_file_size:
            self._next_file()

    def _channel(self, key: int) -> int:
        if key not in self.channel_ids:
            spec = self.topics[key]
            if spec.msgtype not in self.schema_ids:
                self.schema_ids[spec.msgtype] = self.part.register_schema(
                    spec.msgtype, 'ros2msg', spec.schema_text.encode())
            self.channel_ids[key] = self.part.register_channel(
                spec.topic, 'cdr', self.schema_ids[spec.msgtype],
                {'offered_qos_profiles': mcap_format.offered_qos_yaml(spec.offered)})
        return self.channel_ids[key]

    def _next_file(self) -> None:
        self.part.finish()
        self._open(part_path(self.first, len(self.files)))

    def write_open_chunk(self) -> None:
        """Write the messages received since the last chunk (``flush_period``)."""
        self._guard(self.part.write_open_chunk)

    def finish(self) -> None:
        """Finish the file being written: open chunk, ``rosbag2`` record, summary, footer."""
        self._guard(self.part.finish)

    def _rosbag2_record(self, part: McapPart) -> List[Tuple[str, Dict[str, str]]]:
        """Return the ``rosbag2`` record of what ``part`` holds (topics, counts, times)."""
        topics = [{'name': spec.topic, 'type': spec.msgtype, 'qos': spec.offered,
                   'type_hash': spec.type_hash, 'count': part.counts.get(cid, 0)}
                  for spec, cid in ((self.topics[k], c) for k, c in self.channel_ids.items())
                  if cid in part.channels]
        return [('rosbag2', {'serialized_metadata': mcap_format.rosbag2_serialized_metadata(
            os.path.basename(part.path), part.start_ns or 0, part.end_ns or 0, topics)})]
