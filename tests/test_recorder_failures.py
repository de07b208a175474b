"""The recorder and the runner over a real file size limit, and a run split into files.

The limit is ``RLIMIT_FSIZE``, what ``ulimit -f`` sets, given to the running recorder and to
the runner (``prlimit``, once they started their work); the plant and the controller have
none. A small filesystem would need root here (no mount, loop device or FUSE); the full disk
and the failing device are in tests/test_recording_writer.py.
"""

import json
import os
import re
import resource
import signal
import subprocess

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from conftest import PAPER_YAML, experiment_command, spin_until, wait_for
from truss_bringup.experiment import RECORDER_NODE, describe
from truss_bringup.run_experiment import run
from truss_recording import replay
from truss_recording.info import describe as info
from truss_recording.parts import open_mcap
from truss_recording.reader import McapFile
from truss_recording.recover import recover
from truss_runtime.contract import DIAGNOSTICS
from truss_runtime.status import read_status
from truss_studies.analyze import load_run
from truss_studies.run_log import read_run
from truss_studies.tools import recheck

# bytes a file of the recorder may hold (ulimit -f 2048): above its largest chunk
# (chunk_size 1 MiB before compression), so the first chunk is kept however many messages
# the plant sends within the first flush_period, and about a third of a 40-period run
RECORDER_LIMIT = 2048 * 1024
RUNNER_LIMIT = 64 * 1024      # the runner's: less than trajectory.csv needs
STATUS_FILES = (RECORDER_NODE, 'fuzzy_fl_controller', 'truss_plant')


def test_a_run_over_a_file_size_limit_ends_naming_the_recorder(ros_node, tmp_path):
    """The recording stops at the limit cleanly; the run ends, naming the recorder and why.

    The recorder's write fails with EFBIG (not a SIGXFSZ death): it says why on /diagnostics
    (ERROR), in its status file and in its log (the file, the messages written), and exits 1
    without a traceback, taking what still comes, so the lockstep plant goes on until the
    runner, seeing the recorder gone, stops it long before its 40 periods. The runner fails
    naming the recorder, and its own trajectory.csv over its limit is a failure naming the
    file, no part of it left. What was written reads back whole: every state from the first
    on, in info, recover and read_run.
    """
    statuses = []
    ros_node.create_subscription(
        DiagnosticArray, DIAGNOSTICS.name,
        lambda msg: statuses.extend(s for s in msg.status if s.name == '/' + RECORDER_NODE),
        DIAGNOSTICS.qos)
    runner = subprocess.Popen(experiment_command(tmp_path, periods=40.0, timeout=120),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              stdin=subprocess.DEVNULL)
    try:
        status_file = str(tmp_path / f'{RECORDER_NODE}.status.json')
        pid = wait_for(lambda: read_status(status_file).get('pid'), 60, 'the recorder starting')
        resource.prlimit(pid, resource.RLIMIT_FSIZE, (RECORDER_LIMIT, RECORDER_LIMIT))
        wait_for(lambda: all(os.path.exists(tmp_path / f'{name}.status.json')
                             for name in STATUS_FILES), 60, 'the run starting')
        resource.prlimit(runner.pid, resource.RLIMIT_FSIZE, (RUNNER_LIMIT, RUNNER_LIMIT))
        assert spin_until(ros_node, lambda: runner.poll() is not None, 150), 'still running'
        spin_until(ros_node, lambda: any(s.level == DiagnosticStatus.ERROR for s in statuses),
                   5)
    finally:
        if runner.poll() is None:
            runner.kill()
        _, err = runner.communicate(timeout=30)
    recording = str(tmp_path / 'run.mcap')
    status = read_status(status_file)
    failure = status['write_error']
    written = failure['messages_written']
    assert runner.returncode == 1, err
    assert f'FAILED: {RECORDER_NODE} exited early with code 1: {status["fault"]}' in err
    assert failure['errno'] == 'EFBIG' and failure['file'] == recording
    assert "FAILED: cannot write the outputs of the run: [Errno 27] File too large (the " \
           f"incomplete file was removed): '{tmp_path / 'trajectory.csv'}'" in err
    assert not (tmp_path / 'trajectory.csv').exists()
    assert 'Traceback' not in err and 'timed out' not in err
    assert not re.search(r'FAILED: (truss_plant|fuzzy_fl_controller)', err), err
    plant = read_status(str(tmp_path / 'truss_plant.status.json'))['progress']
    assert plant['tau'] < plant['tau_end']                  # ended by the runner, not held
    log = (tmp_path / f'{RECORDER_NODE}.log').read_text()
    assert 'Traceback' not in log
    assert f'recording ended: cannot write {recording}: File too large' in log
    assert f'{written} messages written' in log
    errors = [s for s in statuses if s.level == DiagnosticStatus.ERROR]
    assert errors and errors[0].message == status['fault']
    assert any(v.key == 'messages_written' for v in statuses[0].values)

    steps = list(read_run(recording).states['step'])
    assert len(steps) > 1000 and steps == list(range(len(steps)))    # the first chunk kept
    assert McapFile(recording).contents.message_count == written
    assert ('File state:        finished' in info(recording)) is failure['finished']
    assert recover(recording, str(tmp_path / 'recovered.mcap')).kept == written


def test_a_run_directory_that_cannot_be_made_is_an_error_before_anything_starts(tmp_path):
    """--out under a file: exit 2 naming it, no traceback, no process started."""
    (tmp_path / 'a_file').write_text('')
    out = tmp_path / 'a_file' / 'run'
    result = subprocess.run(experiment_command(out, periods=1.0), capture_output=True,
                            text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert result.returncode == 2 and 'Traceback' not in result.stderr
    assert result.stderr.startswith('run_experiment: error: [Errno 20] Not a directory: '
                                    f"'{tmp_path / 'a_file'}"), result.stderr


def test_a_killed_recorder_ends_a_lockstep_run_naming_it(tmp_path):
    """SIGKILL the recorder mid-run: the plant is not held; the run ends, naming it."""
    runner = subprocess.Popen(experiment_command(tmp_path, periods=40.0, timeout=60),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              stdin=subprocess.DEVNULL)
    try:
        plant = str(tmp_path / 'truss_plant.status.json')
        wait_for(lambda: read_status(plant).get('progress', {}).get('tau', 0) > 0, 60,
                 'the plant stepping')
        os.kill(read_status(str(tmp_path / f'{RECORDER_NODE}.status.json'))['pid'],
                signal.SIGKILL)
        _, err = runner.communicate(timeout=90)
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.communicate()
    assert runner.returncode == 1, err
    assert f'FAILED: {RECORDER_NODE} exited early with code -9' in err
    assert 'timed out' not in err and 'Traceback' not in err
    assert not re.search(r'FAILED: (truss_plant|fuzzy_fl_controller)', err), err
    assert read_status(plant)['progress']['tau'] < read_status(plant)['progress']['tau_end']


def test_a_run_split_into_files_reads_as_one(tmp_path, capsys):
    """max_file_size: run.mcap, run_1.mcap, ...; runner, info, replay, recheck, analyze: one run.

    The runner's own check (every state and command of the lockstep run recorded once)
    passes on the files read as one.
    """
    experiment = describe(str(tmp_path), PAPER_YAML, (), 'lockstep', 1.0).with_parameters(
        RECORDER_NODE, max_file_size=40000, chunk_size=16384)
    assert run(experiment, progress=False, timeout=120) == 0
    recording = str(tmp_path / 'run.mcap')
    files = sorted(p.name for p in tmp_path.glob('run*.mcap'))
    assert len(files) >= 3 and files[:2] == ['run.mcap', 'run_1.mcap']
    assert all(McapFile(str(tmp_path / name)).complete for name in files)
    whole = open_mcap(recording)
    assert whole.paths == [str(tmp_path / name) for name in
                           sorted(files, key=lambda n: int(n[4:-5] or 0))]
    counts = whole.topic_counts()
    assert counts['/truss/state'] == experiment.steps
    text = info(recording)
    assert f"Messages:          {sum(counts.values())}" in text
    assert all(name in text for name in files) and 'File state:        finished' in text
    assert 'Storage id:        mcap\n' in text and 'ROS Distro:        jazzy\n' in text
    played = replay.Recording(recording)
    assert {t: c.count for t, c in played.channels.items()} == counts
    states = [data for topic, _, data in played.messages(['/truss/state'], 0)]
    assert len(states) == experiment.steps
    capsys.readouterr()
    assert recheck.main([recording]) == 0
    assert f'compared: {experiment.commands} commands' in capsys.readouterr().out
    analyzed = load_run(recording)                  # what scripts/analyze reads
    assert len(analyzed.traj.x) == experiment.steps
    written = json.loads((tmp_path / 'metrics.json').read_text())   # the runner's
    assert {k: analyzed.metrics[k] for k in written} == written
