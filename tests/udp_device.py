"""truss_device as a process of the tests, and helpers of the tests that run a driver on it.

The ``truss_device`` fixture that starts these is in conftest.py.
"""

import signal
import time

from conftest import PAPER_YAML

DEVICE_PRIORITY = 60


class Device:
    """truss_device as a process: its output in a log file, its events in a status file.

    The status file is given with ``--status-file``; ``address`` once the device listens
    (the constructor waits for it unless ``wait`` is false: then :meth:`wait_listening`).
    """

    def __init__(self, tmp_path, name, seconds_per_tau, port=0, *args, wait=True):
        from truss_runtime.processes import NodeProcess, find_executable
        self.status_path = str(tmp_path / f'{name}.status.json')
        # the emulator stands for firmware on hardware of its own: sharing two cores with
        # the nodes' SCHED_FIFO 50 loops, it runs one level above them (DEVICE_PRIORITY)
        self.proc = NodeProcess.from_command(
            name, [find_executable('truss_plant', 'truss_device'), '--port', str(port),
                   '--params-file', PAPER_YAML, '--seconds-per-tau', repr(seconds_per_tau),
                   '--priority', str(DEVICE_PRIORITY), '--status-file', self.status_path,
                   *args], str(tmp_path / f'{name}.log'))
        self.proc.start()
        self.address = self.wait_listening() if wait else None

    def wait_listening(self, timeout=15.0) -> str:
        """Wait until the device listens; its address ('host:port')."""
        self.address = self.wait_for(lambda status: status.get('address'), 'listened', timeout)
        return self.address

    def status(self) -> dict:
        """Return what the device last wrote to its status file."""
        from truss_runtime.status import read_status
        return read_status(self.status_path)

    def counter(self, key) -> int:
        """Return one of the device's counters, as its status file last reported them."""
        return self.status().get('counters', {}).get(key, 0)

    def wait_for(self, value_of, what, timeout=10.0):
        """Wait for the device's status to make ``value_of(status)`` true; that value."""
        deadline = time.monotonic() + timeout
        while not value_of(self.status()):
            assert time.monotonic() < deadline and self.proc.poll() is None, \
                f'truss_device never {what}:\n{self.proc.log_tail()}'
            time.sleep(0.02)
        return value_of(self.status())

    def driver(self, timeout=10.0) -> str:
        """Return the address of the device's driver ('host:port'), once it has one."""
        return self.wait_for(lambda status: status.get('driver'), 'took a driver', timeout)

    def log(self):
        with open(self.proc.log_path, encoding='utf-8', errors='replace') as f:
            return f.read()


def lifecycle_state(ros_node, name):
    """Return the lifecycle state of the node ``name``, or None while it does not answer."""
    from lifecycle_client import get_state
    try:
        return get_state(ros_node, name, timeout=2.0)
    except AssertionError:
        return None


def kill9(proc):
    """Kill the NodeProcess ``proc`` with SIGKILL and expect that exit code at teardown."""
    proc.process.send_signal(signal.SIGKILL)
    proc.process.wait(10)
    proc.expected_exit_code = -signal.SIGKILL
