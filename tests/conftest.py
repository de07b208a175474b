"""Shared fixtures and helpers for the tests (run them through scripts/test).

The isolation of every test (its own ROS domain, no process outliving it) is in the root
conftest.py, for the whole suite.
"""

import os
import subprocess
import sys
import time
import warnings

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER_YAML = os.path.join(ROOT, 'config', 'paper.yaml')


class RetriedAttempt(UserWarning):
    """A failed attempt of a test that retries internally (shown in the warnings summary)."""


def report_failed_attempt(what: str, attempt: int, attempts: int, detail: str) -> None:
    """Make a failed attempt of an internal retry visible in the run's output."""
    warnings.warn(RetriedAttempt(f'{what}: attempt {attempt} of {attempts} failed: {detail}'),
                  stacklevel=2)


# ---------------------------------------------------------------- runs of run_experiment
def experiment_command(out, extra=(), **options):
    """Return the command of a ``run_experiment`` run into ``out``.

    The options are the keywords of :func:`truss_bringup.tools.run_experiment.command`
    (default: the paper case, no progress display); ``extra`` arguments go last
    (``--ros-args ...``).
    """
    from truss_bringup.tools.run_experiment import command
    options.setdefault('params', PAPER_YAML)
    options.setdefault('progress', False)
    return [sys.executable, '-m', 'truss_bringup.tools.run_experiment',
            *command(out, **options), *extra]


def run_experiment(out, *, wait=900.0, extra=(), **options):
    """Run ``run_experiment`` into ``out`` to its end, at most ``wait`` seconds.

    Returns the CompletedProcess with its stdout and stderr (see :func:`experiment_command`).
    """
    return subprocess.run(experiment_command(out, extra, **options), capture_output=True,
                          text=True, timeout=wait, stdin=subprocess.DEVNULL)


def start_experiment(out, *, start_new_session=False, **options):
    """Start ``run_experiment`` into ``out`` in the background.

    Returns the Popen, stdout and stderr as text pipes (see :func:`experiment_command`).
    """
    return subprocess.Popen(experiment_command(out, **options), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                            start_new_session=start_new_session)


# ---------------------------------------------------------------- ROS helpers
def _probe_node():
    """Yield an rclpy node in a private context (the ROS domain of now), with an executor."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('test_probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    node.executor_for_test = executor
    yield node
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)


@pytest.fixture
def ros_node():
    """Yield an rclpy node in a private context, with an executor; shut down after the test."""
    yield from _probe_node()


@pytest.fixture(scope='module')
def module_ros_node():
    """As ``ros_node``, for a module: in the domain of the module's fixtures' processes."""
    yield from _probe_node()


def spin_until(node, predicate, timeout: float) -> bool:
    """Spin the node's executor until ``predicate()`` or ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        node.executor_for_test.spin_once(timeout_sec=0.05)
    return predicate()


def wait_for(predicate, timeout: float, what: str, interval: float = 0.02):
    """Poll ``predicate()`` until true; fail naming ``what`` did not happen within ``timeout``.

    Returns the predicate's (true) value.
    """
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            pytest.fail(f'{what}: did not happen within {timeout} s', pytrace=False)
        time.sleep(interval)


@pytest.fixture
def blanked(monkeypatch):
    """Blank the log messages of every process the test starts (tests/blanked_logs.py)."""
    from blanked_logs import blanked_pythonpath
    monkeypatch.setenv('PYTHONPATH', blanked_pythonpath())


@pytest.fixture
def node_processes(tmp_path):
    """Start installed node executables; on teardown stop them and check a clean exit.

    Each gets a status file beside its log (``proc.status()``), which is where a test reads
    what the node did; the log is for people. A test that kills a process on purpose sets its
    ``expected_exit_code``.
    """
    from truss_runtime.processes import NodeProcess, status_path_for
    started = []

    def start(package, executable, *ros_args, name=None):
        log = str(tmp_path / f'{name or executable}.log')
        proc = NodeProcess(name or executable, package, executable, list(ros_args), log,
                           status_path_for(log))
        proc.start()
        started.append(proc)
        return proc

    yield start
    codes = {p.name: p.stop() for p in started}
    for p in started:
        expected = getattr(p, 'expected_exit_code', 0)
        assert codes[p.name] == expected, \
            f'{p.name} exited with {codes[p.name]}:\n{p.log_tail()}'


@pytest.fixture
def truss_device(tmp_path):
    """Start truss_device processes; on teardown stop them and check a clean exit.

    A clean exit is 0, or -9 where a test killed one. Request it before ``node_processes``:
    fixtures end in the reverse order, so the driver stops before its device (a device gone
    first is a fault of the driver, exit code 1).
    """
    started = []

    def start(name, seconds_per_tau, port=0, *args):
        from udp_device import Device
        device = Device(tmp_path, name, seconds_per_tau, port, *args)
        started.append(device)
        return device

    yield start
    codes = {d.proc.name: d.proc.stop() for d in started}
    for d in started:
        expected = getattr(d.proc, 'expected_exit_code', 0)
        assert codes[d.proc.name] == expected, f'{d.proc.name}: {codes[d.proc.name]}\n' \
            + d.proc.log_tail()
