"""Garbage in MCAP files: info, recover, replay and analyze on cut and bit-flipped runs.

One real lockstep run of half a forcing period (1000 plant steps; half a period so that the
module stays within its time), recorded by the recorder in small chunks, is cut
at every chunk boundary (the chunk offsets from its summary's chunk indexes) and at random
offsets, and has bits flipped (Hypothesis, derandomized; and at the places a flip hurts
most: a chunk's frame, the first chunk with the schemas and channels, a message index, the
summary, the footer, the end magic). On every copy each tool ends with a result or a clear
error, never another exception; recover keeps every intact message (each that the mcap
library's streaming reader reads before the cut; each outside the chunk holding a flipped
bit) and names the damage.
"""

from collections import Counter
from dataclasses import dataclass
import io
from pathlib import Path
import random
import struct
from typing import Dict, Tuple

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
import pytest

from conftest import PAPER_YAML
from truss_bringup.experiment import RECORDER_NODE, describe
from truss_bringup.run_experiment import run
from truss_recording import replay as player
from truss_recording.reader import McapReadError
from truss_recording.tools import info, recover, replay
from truss_runtime.param_files import ParameterFileError
from truss_runtime.params import ParameterError
from truss_studies.analyze import load_run
from truss_studies.run_log import NamespaceNotFound
from truss_studies.tools import analyze

PERIODS = 0.5
CHUNK_SIZE = 32768        # bytes before compression: about six chunks in half a period
RANDOM_CUTS = 3
Key = Tuple[str, int, int, bytes]      # topic, log time, sequence, data: one message


@dataclass(repr=False)
class Recorded:
    """The run: its bytes, its chunks (start, end) and the messages of each chunk."""

    path: Path
    data: bytes
    chunks: Dict[Tuple[int, int], Counter]

    def __repr__(self) -> str:
        return f'Recorded({self.path}, {len(self.data)} bytes, chunks {sorted(self.chunks)})'

    def all(self) -> Counter:
        """Every message of the run."""
        return sum(self.chunks.values(), Counter())

    def outside_chunk_at(self, offset: int) -> Counter:
        """Every message but those of the chunk that holds byte ``offset``."""
        return sum((m for (a, b), m in self.chunks.items() if not a <= offset < b), Counter())


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp('run')
    experiment = describe(str(out), PAPER_YAML, [], 'lockstep', PERIODS)
    assert run(experiment.with_parameters(RECORDER_NODE, chunk_size=CHUNK_SIZE),
               progress=False) == 0
    path = Path(experiment.recording)
    data = path.read_bytes()
    chunks = {}
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
        topics = {c.id: c.topic for c in summary.channels.values()}
        for index in summary.chunk_indexes:
            f.seek(index.chunk_start_offset + 9)         # past the opcode and the length
            chunk = Chunk.read(ReadDataStream(f))
            chunks[(index.chunk_start_offset, index.chunk_start_offset + index.chunk_length)] = \
                Counter((topics[m.channel_id], m.log_time, m.sequence, m.data)
                        for m in breakup_chunk(chunk, validate_crc=True)
                        if isinstance(m, Message))
    assert len(chunks) >= 4, f'{len(chunks)} chunks: the cuts need several'
    return Recorded(path, data, chunks)


def streamed(data: bytes) -> Counter:
    """Return the messages the mcap library's streaming reader reads before it stops."""
    found, topics = Counter(), {}
    try:
        for record in StreamReader(io.BytesIO(data), validate_crcs=True).records:
            if isinstance(record, Channel):
                topics[record.id] = record.topic
            elif isinstance(record, Message):
                found[(topics[record.channel_id], record.log_time, record.sequence,
                       record.data)] += 1
    except Exception:  # noqa: BLE001 - wherever the cut makes it stop, in whatever way
        pass
    return found


def indexed(path) -> Counter:
    """Return the messages of a finished file, read through its index."""
    with open(path, 'rb') as f:
        return Counter((c.topic, m.log_time, m.sequence, m.data)
                       for _, c, m in make_reader(f).iter_messages(log_time_order=False))


@dataclass
class Outcome:
    """What each tool did with one damaged copy."""

    info_code: int
    info_out: str
    recover_code: int
    recover_out: str
    kept: Counter
    played: int             # messages replay would publish (-1: refused, ReplayError)
    replay_warning: str
    analyzed: int           # states analyze read (-1: refused with a clear error)


def tools_on(path: Path, tmp_path: Path, capsys) -> Outcome:
    """Run info, recover, replay (its library) and analyze (load_run) on ``path``.

    Any exception other than the tools' documented errors fails the test.
    """
    code = info.main([str(path)])
    info_out = capsys.readouterr()
    assert code == 0 or info_out.err.startswith('info: error: '), info_out.err
    output = tmp_path / f'recovered_{path.name}'
    if output.exists():
        output.unlink()
    rcode = recover.main([str(path), str(output)])
    rout = capsys.readouterr()
    assert rcode == 0 or rout.err.startswith('recover: error: '), rout.err
    kept = indexed(output) if rcode == 0 else Counter()
    warnings = []
    try:
        recording = player.open_recording(str(path), player.PlayOptions(), warnings.append)
        played = sum(1 for _ in recording.messages(sorted(recording.channels),
                                                   recording.start_ns))
    except player.ReplayError:
        played = -1
    try:
        analyzed = len(load_run(str(path)).traj.x)
    except (McapReadError, NamespaceNotFound, ParameterError, ParameterFileError):
        analyzed = -1
    except ValueError as exc:      # load_run's own: no such file, no state recorded
        assert type(exc) is ValueError and str(path) in str(exc), repr(exc)
        analyzed = -1
    return Outcome(code, info_out.out, rcode, rout.out + rout.err, kept, played,
                   ' '.join(warnings), analyzed)


def _messages_line(out: str) -> int:
    return int(next(line for line in out.splitlines() if line.startswith('Messages:')).split()[1])


def check_consistent(outcome: Outcome) -> None:
    """Assert that info, replay and recover agree on what the copy holds."""
    n = sum(outcome.kept.values())
    if outcome.recover_code == 0:
        assert outcome.info_code == 0 and _messages_line(outcome.info_out) == n
        assert outcome.played == (n if n else -1)
    else:
        assert 'not an MCAP file' in outcome.recover_out
        assert outcome.info_code == 2 and outcome.played == -1 and outcome.analyzed == -1


def test_every_tool_on_a_run_cut_at_every_chunk_boundary_and_at_random_offsets(
        recorded, tmp_path, capsys):
    size = len(recorded.data)
    boundaries = {offset for chunk in recorded.chunks for offset in chunk}
    rng = random.Random(22)
    cuts = sorted(boundaries | {0, 8} | {rng.randrange(size) for _ in range(RANDOM_CUTS)})
    seen_states = []
    for cut in cuts:
        path = tmp_path / f'cut_{cut}.mcap'
        path.write_bytes(recorded.data[:cut])
        outcome = tools_on(path, tmp_path, capsys)
        check_consistent(outcome)
        if cut >= 8:
            assert outcome.recover_code == 0
            assert outcome.kept == streamed(recorded.data[:cut]), f'cut at byte {cut}'
            assert 'unfinished: readable up to byte' in outcome.recover_out
            assert 'File state:        UNFINISHED: ' in outcome.info_out
            assert (outcome.played == -1) == (not outcome.kept)
            if outcome.played > 0:
                assert 'is unfinished' in outcome.replay_warning
        seen_states.append(outcome.analyzed)
    assert max(seen_states) > 0 and -1 in seen_states
    shortest = next(cut for cut, n in zip(cuts, seen_states) if n > 0)
    path = tmp_path / f'cut_{shortest}.mcap'
    assert analyze.main([str(path), '--out', str(tmp_path / 'analysis')]) == 0  # figures too
    assert 'analyze: warning: ' in capsys.readouterr().err


def _check_flip(recorded, offset: int, bit: int, tmp_path, capsys) -> Outcome:
    data = bytearray(recorded.data)
    data[offset] ^= 1 << bit
    path = tmp_path / f'flip_{offset}_{bit}.mcap'
    path.write_bytes(bytes(data))
    outcome = tools_on(path, tmp_path, capsys)
    check_consistent(outcome)
    assert outcome.recover_code == 0
    everything = recorded.all()
    assert outcome.kept - everything == Counter(), 'recover made up messages'
    lost = recorded.outside_chunk_at(offset) - outcome.kept
    assert lost == Counter(), f'{sum(lost.values())} intact messages lost (flip at {offset})'
    if outcome.kept != everything:
        assert 'damaged, skipped' in outcome.recover_out
        assert 'File state:        DAMAGED: ' in outcome.info_out
        assert 'damaged' in outcome.replay_warning
    return outcome


@settings(derandomize=True, database=None, deadline=None, max_examples=5,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(where=st.floats(0.0, 1.0, exclude_max=True), bit=st.integers(0, 7))
def test_recover_keeps_every_message_outside_a_flipped_bit_and_names_the_damage(
        recorded, tmp_path, capsys, where, bit):
    _check_flip(recorded, int(where * len(recorded.data)), bit, tmp_path, capsys)


def test_flips_where_they_hurt_most_lose_only_the_chunk_they_hit(recorded, tmp_path, capsys):
    chunks = sorted(recorded.chunks)
    (first, first_end), (second, second_end) = chunks[0], chunks[1]
    size = len(recorded.data)
    footer = size - 8 - 29                   # the footer record, then the end magic
    _, _, summary, _, _ = struct.unpack_from('<BQQQI', recorded.data, footer)
    index_length = struct.unpack_from('<Q', recorded.data, second_end + 1)[0]
    bit = next(b for b in range(9, 24) if any(     # a message index's length now ends
        a < second_end + 9 + (index_length ^ 1 << b) < e for a, e in chunks[2:]))  # in a chunk
    for offset, bit, what, keeps_all in [
            ((first + first_end) // 2, 3, 'the first chunk: schemas and channels', False),
            (second, 2, "a chunk's opcode (a chunk read as a footer)", True),
            (second + 1, 0, "a chunk's length, its lowest bit", True),
            (second + 6, 4, "a chunk's length, a high bit", True),
            (second_end + 2, 1, "a message index's length", True),
            (second_end + 1 + bit // 8, bit % 8, "a message index's length, into a chunk", True),
            (8 + 9 + 3, 7, "the header's profile: the metadata after it is read", True),
            (footer + 10, 0, 'the footer (where the summary starts)', True),
            (summary + 20, 5, 'the summary section', True),
            (size - 1, 0, 'the end magic', True)]:
        outcome = _check_flip(recorded, offset, bit, tmp_path, capsys)
        assert (outcome.kept == recorded.all()) == keeps_all, what
        assert 'damaged, skipped' in outcome.recover_out, what
        assert 'Time mode:         lockstep' in outcome.info_out, what    # the run metadata
    parameters = bytearray(recorded.data)        # run_parameters no longer YAML: '{' -> 'z'
    at = parameters.index(b'ros__parameters: {')
    parameters[at + len('ros__parameters: ')] ^= 1
    path = tmp_path / 'parameters_flipped.mcap'
    path.write_bytes(bytes(parameters))
    outcome = tools_on(path, tmp_path, capsys)   # no CRC covers it: read, but not analyzed
    check_consistent(outcome)
    assert outcome.kept == recorded.all() and outcome.analyzed == -1
    cut_and_flipped = bytearray(recorded.data[:second_end + 1])   # a killed recorder's file
    cut_and_flipped[(first + first_end) // 2] ^= 8
    path = tmp_path / 'killed_and_flipped.mcap'
    path.write_bytes(bytes(cut_and_flipped))
    outcome = tools_on(path, tmp_path, capsys)
    check_consistent(outcome)
    assert outcome.kept - recorded.chunks[chunks[1]] == Counter()
    assert 'whose channel record was in a damaged part: dropped' in outcome.recover_out


def test_replay_plays_a_damaged_run_with_a_warning(recorded, tmp_path, capsys):
    data = bytearray(recorded.data)
    first, first_end = sorted(recorded.chunks)[1]
    data[(first + first_end) // 2] ^= 1
    path = tmp_path / 'damaged.mcap'
    path.write_bytes(bytes(data))
    assert replay.main([str(path), '--rate', '1000']) == 0
    err = capsys.readouterr().err
    assert 'replay: warning: ' in err and 'is damaged' in err and f'byte {first}' in err
