"""``mcap_recorder`` node: records the truss topics to one MCAP file per run.

    ros2 run truss_recording recorder_node --ros-args -p output:=run.mcap [-r __ns:=/rig_a]

The file is what ``ros2 bag record -s mcap`` writes (see :mod:`mcap_format`), so
``ros2 bag play``/``info``, Foxglove and PlotJuggler open it. Messages are stored as the
serialized bytes received (raw subscriptions, nothing re-encoded); log time = receive time
of the node's clock, publish time = the message's header stamp (``/clock``: its time). The
default ``topics`` are the contract's relative names, so a recorder in ``/rig_a`` records
``/rig_a/truss/*`` (and ``/clock``).

Run metadata: with ``run_parameters_file`` (the runner) that file, verbatim, is metadata
``run_parameters`` and ``run_metadata`` is ``run``. Without it (a recording made by hand) the
recorder reads the parameters of the plant and the controller of its namespace from the
running nodes (:mod:`truss_recording.run_metadata`) as soon as both are up, and stores them
as ``run_parameters``, with their time mode and the git revision in ``run``; so ``info`` and
``recheck`` need no ``--params`` for it either.

Durability and write errors (:mod:`truss_recording.writer`): each chunk (at most
``chunk_size`` bytes) goes to the kernel once complete, the open chunk every ``flush_period``
seconds, so a SIGKILL or a write error (a full disk, a file size limit, an I/O error) loses at
most that chunk; everything before reads back. A write error ends the recording at once: the
file is finished where there is room left; the recorder says why, with the file and the
messages written, in its log, on ``/diagnostics`` (ERROR; its counters are there every second)
and in its status file (``fault``, ``write_error``), drops what still comes (it never holds a
lockstep loop back) and exits with code 1. ``max_file_size``/``max_file_duration`` split the
recording as ``ros2 bag record --max-bag-size``/``--max-bag-duration`` do (``run.mcap``,
``run_1.mcap``, ...; :mod:`truss_recording.parts`).

On SIGINT/SIGTERM the recorder first takes the messages already on their way
(:meth:`McapRecorderNode.drain`): it goes on until it knows nothing more is coming on any
recorded topic, at most ``drain_limit`` seconds, and logs what it still expected when it gave
up; then the file is finished properly (statistics, summary, ``rosbag2`` record).
A topic is complete when no publisher of it is left in the graph (one that is gone sends
nothing more; a killed one stays in the graph until its lease ends) or, with ``last_step``
(the step of the run's last state), once that state is recorded and, in lockstep, the
command and status answering the last request recorded. Messages already taken into the
local queue are written before the file is finished.
"""

import os
import time
from typing import Dict, Optional

from rclpy.node import Node

from truss_recording import mcap_format
from truss_recording.cdr_fields import REQUEST_OFFSET, loop_step, stamp_ns
from truss_recording.run_metadata import RunParameterReader
from truss_recording.writer import RecordingWriteError, RecordingWriter
from truss_runtime.clocks import steady_clock
from truss_runtime.contract import (
    LOOP_TOPICS,
    RECORDED_TOPICS,
    STATE,
    Topic,
    find_topic,
    resolve,
    wait_for_all_acked,
)
from truss_runtime.diagnostics import CounterDiagnostics
from truss_runtime.params import DOUBLE, INTEGER, STRING, STRING_ARRAY, ParamSpec
from truss_runtime.provenance import git_revision
from truss_runtime.ros_params import declare_validated
from truss_runtime.spin import StartupError, spin_node
from truss_runtime.status import STATUS_FILE, StatusFile

RUN_PARAMETERS_PERIOD = 0.2    # wall seconds between looks for the loop nodes' parameters
RUN_PARAMETERS_GRACE = 2.0     # on SIGINT/SIGTERM: wall seconds to finish a read under way
DIAGNOSTICS_ACK = 1.0          # after a write error: wall seconds for /diagnostics readers


def recorded_topic(name: str, namespace: str = '/') -> Optional[Topic]:
    """Return the contract topic of a recordable name resolved in ``namespace``, or None.

    Recordable: a truss topic (relative, 'truss/state', or resolved, '/rig_a/truss/state') or
    /clock.
    """
    found = find_topic(resolve(name, namespace))
    return found[0] if found is not None and found[0] in RECORDED_TOPICS else None


RECORDER_PARAMS = [
    ParamSpec('output', STRING, '', 'MCAP file to write (default: '
              'truss_<wall time>.mcap in the working directory); must not exist.',
              read_only=True),
    ParamSpec('topics', STRING_ARRAY, [t.name for t in RECORDED_TOPICS],
              'Topics to record, relative ones in the namespace of the recorder; any of '
              + ', '.join(t.name for t in RECORDED_TOPICS) + ', or a truss topic of another '
              'namespace (e.g. /rig_a/truss/state).',
              check=lambda t: len(t) > 0 and all(recorded_topic(name) for name in t),
              check_text='non-empty, each a truss topic', read_only=True),
    ParamSpec('chunk_size', INTEGER, 1 << 20, 'Largest MCAP chunk, bytes.',
              minimum=1024, maximum=1 << 30, read_only=True),
    ParamSpec('compression', STRING, 'zstd', 'Chunk compression.',
              choices=('zstd', 'lz4', 'none'), read_only=True),
    ParamSpec('flush_period', DOUBLE, 1.0, 'Write the open chunk at least this often (wall '
              'seconds): with chunk_size, the most a SIGKILL or a write error can lose.',
              minimum=0.0, exclusive_minimum=True, read_only=True),
    ParamSpec('max_file_size', INTEGER, 0, 'Go on in a new file (output with _1, _2 ... '
              'before the extension) once a file reaches this many bytes, as ros2 bag record '
              '--max-bag-size (0: one file).', minimum=0, read_only=True),
    ParamSpec('max_file_duration', DOUBLE, 0.0, 'Go on in a new file before a message that '
              'would make a file longer than this (seconds of log time), as ros2 bag record '
              '--max-bag-duration (0: no limit).', minimum=0.0, read_only=True),
    ParamSpec('drain_limit', DOUBLE, 5.0, 'On SIGINT/SIGTERM: keep taking messages until '
              'every recorded topic is complete (no publisher left, or last_step recorded), '
              'at most this many seconds (0: stop at once, as ros2 bag record).',
              minimum=0.0, read_only=True),
    ParamSpec('last_step', INTEGER, -1, "Step of the run's last state (-1: not known); on "
              'SIGINT/SIGTERM the recording is complete once it and the answer to the last '
              'lockstep request are recorded.', minimum=-1, read_only=True),
    ParamSpec('run_parameters_file', STRING, '', 'ROS parameter file of the run, stored '
              "verbatim as metadata 'run_parameters' (empty: the parameters of the plant and "
              "the controller of the recorder's namespace are read from the running nodes, "
              "with the time mode and the git revision for metadata 'run').", read_only=True),
    ParamSpec('run_metadata', STRING_ARRAY, [''], "key=value pairs stored as metadata 'run' "
              '(e.g. time_mode, git revision).', read_only=True),
    STATUS_FILE,
]

class McapRecorderNode(Node):
    """Raw subscriptions to the truss topics, written into one MCAP file."""

    def __init__(self):
        super().__init__('mcap_recorder')
        p = declare_validated(self, RECORDER_PARAMS)
        self.params = p
        path = p['output'] or f"truss_{time.strftime('%Y%m%d_%H%M%S')}.mcap"
        if os.path.exists(path):
            raise StartupError(f"parameter 'output' = {path!r}: the file exists; "
                               'the recorder never overwrites a run')
        self.path = path
        self.status = StatusFile(p['status_file'], self.get_fully_qualified_name())
        self.status.update(output=os.path.abspath(path))
        self.store = mcap_format.truss_typestore()
        try:
            self.writer = RecordingWriter(path, p['chunk_size'], p['compression'],
                                          p['max_file_size'],
                                          int(p['max_file_duration'] * 1e9))
        except RecordingWriteError as exc:
            raise StartupError(exc.report()) from None
        except OSError as exc:
            raise StartupError(f"parameter 'output' = {path!r}: cannot create it: "
                               f'{exc.strerror}') from None
        self.failure: Optional[RecordingWriteError] = None
        self.done = False
        self.exit_code = 0
        self.keys = {}                  # topic -> its key in the writer
        self.counts = {}
        self.sequence = 0
        self.last_steps = {}            # topic -> step of the newest message with one
        self.last_request = {}          # namespace -> step of its newest lockstep request
        self.finished = False
        self.topics: Dict[str, tuple] = {}      # resolved name -> (contract topic, namespace)
        for name in p['topics']:
            topic, resolved = recorded_topic(name), self.resolve_topic_name(name)
            self.topics[resolved] = find_topic(resolved) or (topic, self.get_namespace())
            self.create_subscription(topic.msg_class(), resolved,
                                     lambda data, t=resolved: self._on_message(t, data),
                                     topic.qos, raw=True)
        self.create_timer(p['flush_period'], lambda: self._write(self.writer.write_open_chunk),
                          clock=steady_clock())
        self.diagnostics = CounterDiagnostics(self, self.counts, (), live=self._live_values,
                                              status=self.status)
        self.run_reader = None
        self._start_run_metadata()
        self.get_logger().info(f"recording {', '.join(self.topics)} to {path}")

    # -------------------------------------------------------------- run metadata
    def _user_run_metadata(self) -> dict:
        return dict(item.split('=', 1) for item in self.params['run_metadata'] if '=' in item)

    def _start_run_metadata(self) -> None:
        """Write the runner's metadata now, or read the running nodes' parameters."""
        p = self.params
        if p['run_parameters_file']:
            with open(p['run_parameters_file'], encoding='utf-8') as f:
                self._write(self.writer.add_metadata, 'run_parameters', {'yaml': f.read()})
            if self._user_run_metadata():
                self._write(self.writer.add_metadata, 'run', self._user_run_metadata())
            return
        self.run_reader = RunParameterReader(self, self.get_namespace())
        self.run_timer = self.create_timer(RUN_PARAMETERS_PERIOD, self._read_run_parameters,
                                           clock=steady_clock())

    def _read_run_parameters(self) -> None:
        if self.run_reader is None or not self.run_reader.poll() or self.finished:
            return
        self._write(self.writer.add_metadata, 'run_parameters',
                    {'yaml': self.run_reader.run_parameters()})
        self._write(self.writer.add_metadata, 'run',
                    {**self.run_reader.run(), **self._user_run_metadata()})
        nodes = self.run_reader.nodes()
        self.run_reader = None
        self.destroy_timer(self.run_timer)
        self.status.update(run_parameters=nodes)
        self.get_logger().info(f"run parameters read from {', '.join(nodes)}")

    def _finish_run_metadata(self, executor) -> None:
        """Complete a read of the run parameters under way before the file is finished.

        At most RUN_PARAMETERS_GRACE; if it does not complete, 'run' is stored without them.
        """
        if self.run_reader is None:
            return
        if self.run_reader.all_found:
            deadline = time.monotonic() + RUN_PARAMETERS_GRACE
            while self.run_reader is not None and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
        if self.run_reader is None:
            return
        found = ', '.join(self.run_reader.nodes()) or 'no plant or controller'
        self.get_logger().warn(
            f"no run parameters recorded ({found} found in namespace {self.get_namespace()}): "
            'give --params to the offline tools')
        self._write(self.writer.add_metadata, 'run', {'git_revision': git_revision(),
                                                      **self._user_run_metadata()})
        self.run_reader = None

    # -------------------------------------------------------------- writing
    def _write(self, method, *args) -> bool:
        """Call a method of the writer; on a write error end the recording (False)."""
        if self.failure is not None:
            return False
        try:
            method(*args)
            return True
        except RecordingWriteError as exc:
            self._fail(exc)
            return False

    def _fail(self, error: RecordingWriteError) -> None:
        """End the recording on a write error: say why, everywhere, and end the process."""
        self.failure = error
        self.finished = True            # messages still coming are taken and dropped
        self.run_reader = None
        report = error.report()
        self.get_logger().error(f'recording ended: {report}')
        self.status.update(fault=report, write_error=error.record(), files=error.files,
                           counters={**self.counts, **self._live_values()}, final=True)
        self.diagnostics.fault = report
        self.diagnostics.publish()
        wait_for_all_acked(self.diagnostics.publisher, DIAGNOSTICS_ACK)
        self.done = True
        self.exit_code = 1

    def _live_values(self) -> dict:
        """Return what /diagnostics and the status file carry beside the counts per topic."""
        return {'messages_written': self.writer.written, 'file': self.writer.files[-1],
                'files': len(self.writer.files)}

    # -------------------------------------------------------------- messages
    def _key(self, topic: str) -> int:
        """Declare ``topic`` to the writer with what its publishers offer now; its key."""
        msgtype = self.topics[topic][0].type_name
        offered = [mcap_format.offered_qos(info.qos_profile)
                   for info in self.get_publishers_info_by_topic(topic)]
        self.keys[topic] = self.writer.add_topic(
            topic, msgtype, mcap_format.schema_text(self.store, msgtype), offered,
            self.store.hash_rihs01(msgtype))
        self.counts[topic] = 0
        return self.keys[topic]

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.finished:
            return
        key = self.keys[topic] if topic in self.keys else self._key(topic)
        now = self.get_clock().now().nanoseconds
        self.sequence += 1
        self.counts[topic] += 1
        if not self._write(self.writer.add_message, key, now, data, stamp_ns(data),
                           self.sequence):
            return
        kind, namespace = self.topics[topic]
        if kind in LOOP_TOPICS:
            parsed = loop_step(data)
            if parsed is not None:
                step, offset = parsed
                self.last_steps[topic] = max(step, self.last_steps.get(topic, -1))
                if kind == STATE and data[offset + REQUEST_OFFSET]:
                    self.last_request[namespace] = step

    def still_expected(self) -> list:
        """Return what the recorded topics may still bring: one line per incomplete topic.

        A topic is complete when no publisher of it is left, or when ``last_step`` is known
        and its last message is recorded: the state of ``last_step``; for commands and status
        the answer to the last lockstep request of their namespace (a realtime run has none:
        its controller publishes until it is stopped); /clock with the states.
        """
        last_step = self.params['last_step']
        states_done = {namespace: last_step >= 0 and self.last_steps.get(name, -1) >= last_step
                       for name, (kind, namespace) in self.topics.items() if kind == STATE}
        all_states_done = bool(states_done) and all(states_done.values())
        pending = []
        for topic, (kind, namespace) in self.topics.items():
            state_done = states_done.get(namespace, False)
            request = self.last_request.get(namespace)
            if kind == STATE:
                done = state_done
            elif kind in LOOP_TOPICS:
                done = (state_done and request is not None
                        and self.last_steps.get(topic, -1) >= request)
            else:
                done = all_states_done         # /clock goes with the states
            publishers = 0 if done else self.count_publishers(topic)
            if done or publishers == 0:
                continue
            line = (f'{topic}: {publishers} publisher(s) left, '
                    f'{self.counts.get(topic, 0)} recorded')
            if topic in self.last_steps:
                line += f', last step {self.last_steps[topic]}'
            if kind == STATE and last_step >= 0:
                line += f' of {last_step}'
            elif kind in LOOP_TOPICS and state_done and request is not None:
                line += f' (the last request was step {request})'
            pending.append(line)
        return pending

    def drain(self, executor) -> None:
        """On SIGINT/SIGTERM: take what is on its way until nothing more can come.

        Ends when :meth:`still_expected` is empty, or after ``drain_limit`` seconds (then it
        warns with what was still expected); then takes what is already queued locally. A
        read of the run parameters under way is completed first.
        """
        self._finish_run_metadata(executor)
        limit = self.params['drain_limit']
        if limit <= 0.0 or self.failure is not None:
            return
        start = time.monotonic()
        before = sum(self.counts.values())
        pending = self.still_expected()
        while pending and time.monotonic() - start < limit:
            executor.spin_once(timeout_sec=0.05)
            pending = self.still_expected()
        queued = self._take_queued(executor)
        if pending:
            pending = self.still_expected()
        taken = sum(self.counts.values()) - before
        elapsed = time.monotonic() - start
        self.status.update(drain={'complete': not pending, 'seconds': elapsed, 'taken': taken,
                                  'from_local_queue': queued, 'still_expected': pending})
        if pending:
            self.get_logger().warn(
                f'drain_limit {limit:g} s reached ({taken} messages taken); still expected: '
                + '; '.join(pending))
        else:
            self.get_logger().info(f'drain complete in {elapsed:.3f} s: {taken} messages '
                                   f'taken ({queued} from the local queue), every topic '
                                   'complete')

    def _take_queued(self, executor) -> int:
        """Write the messages already in the local queue (events the executor holds)."""
        taken, idle = 0, 0
        while idle < 2:             # a timer event may come between two messages
            before = sum(self.counts.values())
            executor.spin_once(timeout_sec=0.01)
            new = sum(self.counts.values()) - before
            taken += new
            idle = 0 if new else idle + 1
        return taken

    def finish(self) -> None:
        """Write the open chunk, the rosbag2 record, statistics and summary; close the file."""
        if self.finished:
            return
        if self.run_reader is not None:      # ended without a drain (e.g. a shutdown)
            self._write(self.writer.add_metadata, 'run', {'git_revision': git_revision(),
                                                          **self._user_run_metadata()})
            self.run_reader = None
        self.finished = True
        if not self._write(self.writer.finish):
            return
        self.status.update(counters={**self.counts, **self._live_values()},
                           files=self.writer.files, final=True)
        self.get_logger().info(f"wrote {', '.join(self.writer.files)}: " + ', '.join(
            f'{t} {n}' for t, n in self.counts.items()))

    def destroy_node(self) -> None:
        """Finish the file, then destroy."""
        self.finish()
        super().destroy_node()


def main(args=None) -> int:
    """Entry point of ``ros2 run truss_recording recorder_node``."""
    return spin_node(McapRecorderNode, 'mcap_recorder', args)


if __name__ == '__main__':
    raise SystemExit(main())
