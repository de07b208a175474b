"""The recorder's writer when a write fails, and a recording split into files; no ROS started.

A full disk (ENOSPC) and a failing device (EIO) come from tests/faulty_disk.py, in place of
the writer's ``os``; a real file size limit (EFBIG) is in tests/test_recorder_failures.py.
"""

import errno
import os
from pathlib import Path

from faulty_disk import FaultyOs
from mcap.reader import SeekingReader
import pytest
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader

from truss_msgs.msg import ForceCommand, TrussState
from truss_recording import mcap_format, part_writer
from truss_recording.parts import open_mcap
from truss_recording.reader import McapFile
from truss_recording.recover import recover
from truss_recording.writer import RecordingWriteError, RecordingWriter
from truss_runtime.contract import LOOP_QOS

STATE_TYPE = 'truss_msgs/msg/TrussState'
COMMAND_TYPE = 'truss_msgs/msg/ForceCommand'
CHUNK = 4096
START_NS = 1_700_000_000_000_000_000
STORE = mcap_format.truss_typestore()


def state(step: int) -> bytes:
    """Return the serialized state of ``step`` (its bytes say the step)."""
    return serialize_message(TrussState(step=step, tau=step * 0.01, x=step * 1e-3))


def add_topic(writer, topic: str, msgtype: str) -> int:
    """Declare a topic to ``writer`` as the recorder does; return its key."""
    return writer.add_topic(topic, msgtype, mcap_format.schema_text(STORE, msgtype),
                            [mcap_format.offered_qos(LOOP_QOS)], STORE.hash_rihs01(msgtype))


def record(path, steps, chunk_size=CHUNK, commands=False, **options):
    """Write states 0..steps-1, 1 ms of log time apart, as the recorder does.

    With ``commands``, each state after the command of its step (at the same log time).
    Returns (writer, messages given); a RecordingWriteError ends the writing and is
    returned as the writer's ``error``.
    """
    writer = RecordingWriter(str(path), chunk_size=chunk_size, **options)
    command_key = add_topic(writer, '/truss/force_command', COMMAND_TYPE) if commands else None
    key = add_topic(writer, '/truss/state', STATE_TYPE)
    writer.add_metadata('run', {'time_mode': 'lockstep'})
    given = 0
    try:
        for step in range(steps):
            log_time = START_NS + step * 1_000_000
            if commands:
                given += 1
                writer.add_message(command_key, log_time,
                                   serialize_message(ForceCommand(step=step)), step, 2 * step)
            given += 1
            writer.add_message(key, log_time, state(step), step, 2 * step + 1)
        writer.finish()
    except RecordingWriteError:
        pass
    return writer, given


def steps_in(path, topic='/truss/state') -> list:
    """Return the steps of every message of ``topic`` the recording holds, in order."""
    return [msg.step for _, _, msg in open_mcap(str(path)).decoded_messages([topic])]


def chunks_of(tmp_path, steps, chunk_size=CHUNK, commands=False):
    """Return the chunk indexes of the recording of ``steps`` states, written without fault.

    A recording of the same states into a file of the same name has the same bytes.
    """
    (tmp_path / 'whole').mkdir()
    record(tmp_path / 'whole' / 'run.mcap', steps, chunk_size, commands)
    with open(tmp_path / 'whole' / 'run.mcap', 'rb') as f:
        return SeekingReader(f).get_summary().chunk_indexes


def steps_until(chunk) -> int:
    """Return how many states the chunks up to ``chunk`` hold (1 ms of log time a state)."""
    return (chunk.message_end_time - START_NS) // 1_000_000 + 1


@pytest.mark.parametrize('error, broken', [(errno.ENOSPC, False), (errno.EIO, True)],
                         ids=['disk full', 'i/o error'])
def test_a_write_error_keeps_every_message_written_before_it(tmp_path, monkeypatch, error,
                                                             broken):
    """A write fails inside the third chunk: the two before stay, only the third is lost.

    A full disk: the cut frees the torn chunk's space, so the file is finished there (summary,
    indexes, footer: the indexed readers and rosbags read it). A broken device: the file ends
    after its last complete record, which the readers and recover read.
    """
    chunks = chunks_of(tmp_path, 2000, 32768)
    torn = chunks[2]
    monkeypatch.setattr(part_writer, 'os', FaultyOs(
        torn.chunk_start_offset + torn.chunk_length // 2, error, broken))
    path = tmp_path / 'run.mcap'
    writer, given = record(path, 2000, 32768)
    failure = writer.error
    assert failure.errno == error and failure.files == [str(path)]
    assert str(path) in failure.report() and f'{failure.written} messages' in failure.report()
    assert failure.written == steps_until(chunks[1])
    assert failure.lost == steps_until(torn) - steps_until(chunks[1]) == given - failure.written
    assert steps_in(path) == list(range(failure.written))
    assert failure.finished is not broken
    if not broken:
        with open(path, 'rb') as f:
            summary = SeekingReader(f, validate_crcs=True).get_summary()
        assert summary.statistics.message_count == failure.written
        with AnyReader([path], default_typestore=STORE) as bag:
            assert bag.message_count == failure.written
    else:
        contents = McapFile(str(path)).contents
        assert not contents.complete and contents.end_offset == os.path.getsize(path)
        assert os.path.getsize(path) == torn.chunk_start_offset
        report = recover(str(path), str(tmp_path / 'recovered.mcap'))
        assert report.kept == failure.written


def test_a_chunk_whose_index_is_cut_is_kept_and_the_file_ends_after_it(tmp_path, monkeypatch):
    """The disk fills inside the message index after a chunk: the chunk's messages stay.

    No room is left for a summary either: the file ends after its last complete record.
    """
    second = chunks_of(tmp_path, 600)[1]
    end_of_second = second.chunk_start_offset + second.chunk_length
    monkeypatch.setattr(part_writer, 'os', FaultyOs(end_of_second + 3, errno.ENOSPC))
    path = tmp_path / 'run.mcap'
    writer, _ = record(path, 600)
    failure = writer.error
    assert (failure.written, failure.lost, failure.finished) == (steps_until(second), 0, False)
    assert steps_in(path) == list(range(steps_until(second)))
    assert os.path.getsize(path) == end_of_second       # the torn index record is cut


def test_a_chunk_index_names_every_message_index_of_its_chunk_or_none(tmp_path, monkeypatch):
    """The disk fills inside the second of a chunk's message indexes (the states').

    The cut frees enough for the summary, whose index of that chunk names no message index
    (naming the commands' alone would hide the chunk's states from an indexed reader asked
    for the states).
    """
    chunks = chunks_of(tmp_path, 4000, 131072, commands=True)
    states = 2                                              # the states' channel id
    chunk = next(c for c in chunks if c.message_index_offsets[states]
                 == max(c.message_index_offsets.values()))
    index_end = chunk.chunk_start_offset + chunk.chunk_length + chunk.message_index_length
    capacity = (chunk.message_index_offsets[states] + index_end) // 2
    monkeypatch.setattr(part_writer, 'os', FaultyOs(capacity, errno.ENOSPC))
    path = tmp_path / 'run.mcap'
    writer, _ = record(path, 4000, 131072, commands=True)
    failure = writer.error
    assert failure.finished and failure.lost == 0
    with open(path, 'rb') as f:
        summary = SeekingReader(f).get_summary()
    assert summary.chunk_indexes[-1].message_index_offsets == {}
    states = steps_in(path)                                 # read through the index
    commands = steps_in(path, '/truss/force_command')
    assert commands == list(range(steps_until(chunk))) and states == list(range(len(states)))
    assert len(states) + len(commands) == failure.written and len(states) >= len(commands) - 1


def test_max_file_size_and_duration_split_a_recording_read_as_one(tmp_path):
    """Files after the size or duration limit, named run_1.mcap, ...; read as one."""
    by_size, _ = record(tmp_path / 'size.mcap', 2000, max_file_size=20000)
    names = [os.path.basename(f) for f in by_size.files]
    assert names[:3] == ['size.mcap', 'size_1.mcap', 'size_2.mcap'] and len(names) > 3
    for name in names:
        part = McapFile(str(tmp_path / name))
        assert part.complete and part.metadata['run'] == {'time_mode': 'lockstep'}
        assert os.path.getsize(tmp_path / name) < 20000 + CHUNK + 4096
    assert steps_in(tmp_path / 'size.mcap') == list(range(2000))
    assert open_mcap(str(tmp_path / 'size.mcap')).topic_counts() == {'/truss/state': 2000}

    by_time, _ = record(tmp_path / 'time.mcap', 2000, max_file_duration=500_000_000)
    assert len(by_time.files) == 4                      # 2 s of log time, 0.5 s a file
    for path in by_time.files:
        first, last = McapFile(path).channel_time_ranges()
        assert max(last.values()) - min(first.values()) < 500_000_000
    assert steps_in(tmp_path / 'time.mcap') == list(range(2000))


def test_only_the_files_of_one_recording_are_read_as_one(tmp_path):
    """A file that merely has the next name, from another recording, is not read with it."""
    record(tmp_path / 'a.mcap', 400, max_file_size=8000)
    other, _ = record(tmp_path / 'b.mcap', 400, max_file_size=8000)
    in_first = McapFile(str(tmp_path / 'a.mcap')).contents.message_count
    (tmp_path / 'a_1.mcap').unlink()
    os.rename(other.files[1], tmp_path / 'a_1.mcap')    # the same name, another recording
    assert type(open_mcap(str(tmp_path / 'a.mcap'))) is McapFile     # a.mcap alone
    assert steps_in(tmp_path / 'a.mcap') == list(range(in_first))


def test_a_next_file_that_exists_ends_the_recording(tmp_path):
    """The recorder never overwrites: a next file that exists ends the recording there."""
    (tmp_path / 'run_1.mcap').write_bytes(b'keep me')
    writer, _ = record(tmp_path / 'run.mcap', 2000, max_file_size=20000)
    failure = writer.error
    assert failure.errno == errno.EEXIST and 'not created' in failure.report()
    assert (tmp_path / 'run_1.mcap').read_bytes() == b'keep me'
    assert McapFile(str(tmp_path / 'run.mcap')).complete
    assert steps_in(tmp_path / 'run.mcap') == list(range(failure.written))
    assert Path(failure.files[0]).name == 'run.mcap' and failure.lost == 0
