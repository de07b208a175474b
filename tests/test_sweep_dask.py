"""scripts/sweep on Dask: bit-identical results whatever the cluster, --resume, faults.

The multi-process test runs a real ``dask scheduler`` and two ``dask worker`` processes on
127.0.0.1 (ephemeral ports, no dashboard), SIGKILLs one worker while it holds a batch, and
checks that the sweep still completes with the files of a LocalCluster run, byte for byte.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

SWEEP = [sys.executable, '-m', 'truss_studies.tools.sweep']
MC = ['montecarlo', '--periods', '1', '--seed', '11', '--gamma-spread', '0.1', '--quiet']
RESULT_FILES = ('montecarlo.csv', 'summary.json')


def _sweep(args, timeout=600, **kwargs):
    return subprocess.run(SWEEP + args, capture_output=True, text=True, timeout=timeout,
                          **kwargs)


def _results(out):
    return {name: (out / name).read_bytes() for name in RESULT_FILES}


def _wait(condition, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f'within {timeout} s: {what}')


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    """2500 scenarios x 3 modes on a LocalCluster of 1 worker, batches of 1000."""
    out = tmp_path_factory.mktemp('sweep') / 'ref'
    proc = _sweep(MC + ['--scenarios', '2500', '--workers', '1', '--batch-size', '1000',
                        '--out', str(out)])
    assert proc.returncode == 0, proc.stderr
    return out


def test_results_are_bit_identical_for_any_workers_and_batch_size(reference, tmp_path):
    out = tmp_path / 'two'
    proc = _sweep(MC + ['--scenarios', '2500', '--workers', '2', '--batch-size', '2000',
                        '--out', str(out)])
    assert proc.returncode == 0, proc.stderr
    assert _results(out) == _results(reference)
    assert len(list((out / 'batches').glob('montecarlo-*.npy'))) == 2
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['runs'] == 7500 and 'wall_seconds' not in summary
    assert json.loads((out / 'run.json').read_text())['workers'] == 2


def test_resume_computes_only_the_missing_batches(reference, tmp_path):
    out = tmp_path / 'resumed'
    proc = _sweep(MC + ['--scenarios', '2500', '--workers', '1', '--batch-size', '1000',
                        '--out', str(out)])
    assert proc.returncode == 0, proc.stderr
    files = sorted((out / 'batches').glob('montecarlo-*.npy'))
    assert len(files) == 3
    files[1].unlink()                                     # as if interrupted before it
    kept = {f: f.stat().st_mtime_ns for f in (files[0], files[2])}
    proc = _sweep(MC + ['--scenarios', '2500', '--workers', '1', '--batch-size', '1000',
                        '--resume', '--out', str(out)])
    assert proc.returncode == 0, proc.stderr
    assert files[1].exists()
    assert {f: f.stat().st_mtime_ns for f in kept} == kept   # not computed again
    assert _results(out) == _results(reference)
    other_seed = [('12' if a == '11' else a) for a in MC]
    proc = _sweep(other_seed + ['--scenarios', '2500', '--workers', '1', '--batch-size', '1000',
                                '--resume', '--out', str(out)])
    assert proc.returncode == 2 and 'holds the batches of another' in proc.stderr, proc.stderr


def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_is_a_clear_error(tmp_path):
    address = f'tcp://127.0.0.1:{_free_port()}'
    proc = _sweep(MC + ['--scenarios', '10', '--scheduler', address, '--connect-timeout', '2',
                        '--out', str(tmp_path / 'x')], timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert f'cannot reach the Dask scheduler at {address}' in proc.stderr
    assert 'Traceback' not in proc.stderr
    env = dict(os.environ, DASK_SCHEDULER_ADDRESS=address)       # the same from the variable
    proc = _sweep(MC + ['--scenarios', '10', '--connect-timeout', '2',
                        '--out', str(tmp_path / 'y')], timeout=120, env=env)
    assert proc.returncode == 2 and address in proc.stderr, proc.stderr


def _start(args, log):
    return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def test_remote_cluster_survives_a_killed_worker(reference, tmp_path):
    from distributed import Client
    dask = os.path.join(os.path.dirname(sys.executable), 'dask')
    scheduler_file = tmp_path / 'scheduler.json'
    procs = []
    log = open(tmp_path / 'cluster.log', 'w')
    try:
        procs.append(_start([dask, 'scheduler', '--host', '127.0.0.1', '--port', '0',
                             '--no-dashboard', '--scheduler-file', str(scheduler_file)], log))
        _wait(scheduler_file.exists, 60, 'the scheduler wrote its scheduler file')
        address = json.loads(scheduler_file.read_text())['address']
        assert address.startswith('tcp://127.0.0.1:')
        for _ in range(2):
            procs.append(_start([dask, 'worker', address, '--host', '127.0.0.1',
                                 '--nthreads', '1', '--memory-limit', '1GiB', '--no-nanny',
                                 '--no-dashboard'], log))
        client = Client(address, timeout='30s')
        client.wait_for_workers(2, timeout=120)
        workers = {pid: a for a, pid in client.run(os.getpid).items()}
        out = tmp_path / 'remote'
        sweep = subprocess.Popen(
            SWEEP + MC + ['--scenarios', '2500', '--scheduler', address, '--batch-size', '1000',
                          '--out', str(out)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        victim = procs[1].pid
        _wait(lambda: client.processing().get(workers[victim]), 300,
              'the worker to be killed got a batch')
        os.kill(victim, signal.SIGKILL)
        procs[1].wait(timeout=30)
        stdout, stderr = sweep.communicate(timeout=600)
        assert sweep.returncode == 0, stderr
        assert _results(out) == _results(reference)
        _wait(lambda: len(client.scheduler_info()['workers']) == 1, 60,
              'the scheduler to drop the killed worker')
        client.close()
    finally:
        # the workers first, each gone before the next signal, the scheduler last: a worker
        # told to stop (SIGTERM) while its scheduler closes cancels its own close and hangs
        # (a CancelledError in distributed's Worker.close, from rpc.close)
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=30)
        log.close()
