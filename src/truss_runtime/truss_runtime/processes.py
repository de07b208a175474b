"""The one process supervisor of runner, bench and tests.

It starts processes as ``ros2 run`` does, stops them as ``ros2 launch`` does, and reads what
they report in their status files (:mod:`truss_runtime.status`), never their logs.
``ros2 run PKG EXE`` resolves ``<prefix of PKG>/lib/PKG/EXE`` through the ament index;
``ros2 launch`` stops its processes with SIGINT, then escalates to SIGTERM and SIGKILL.
"""

import os
import signal
import subprocess
import sys
from typing import Dict, List, Optional, Sequence

from ament_index_python.packages import PackageNotFoundError, get_package_prefix

from truss_runtime.status import read_status


def find_executable(package: str, executable: str) -> str:
    """Return the path of ``executable`` of ``package``, as ``ros2 run`` finds it.

    Parameters
    ----------
    package : str
        The ROS package, found through the ament index (AMENT_PREFIX_PATH).
    executable : str
        The executable's name in ``<prefix>/lib/<package>``.

    Returns
    -------
    str
        The path of an executable file.

    Raises
    ------
    FileNotFoundError
        If the package is not in the ament index or has no such executable.
    """
    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError:
        raise FileNotFoundError(f"package '{package}' not found in the ament index "
                                '(AMENT_PREFIX_PATH); source scripts/env.sh or '
                                'install/setup.bash') from None
    path = os.path.join(prefix, 'lib', package, executable)
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        raise FileNotFoundError(f"no executable '{executable}' in package '{package}' "
                                f'(looked for {path})')
    return path


def die_with_parent() -> None:
    """In the child: get SIGTERM when the runner dies, even by SIGKILL (Linux prctl)."""
    try:
        import ctypes
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass   # not Linux: orphans are then possible, as with ros2 launch


class NodeProcess:
    """One supervised process (a node, or any command), its output in a log file.

    ``NodeProcess(name, package, executable, ros_args, log_path)`` runs an installed
    executable as ``ros2 run PACKAGE EXECUTABLE --ros-args ROS_ARGS`` does;
    :meth:`from_command` runs any command line. The child gets SIGTERM when its supervisor
    dies (:func:`die_with_parent`); :meth:`stop` ends it as ``ros2 launch`` does. With
    ``status_path``, the process is given ``-p status_file:=STATUS_PATH`` (after its other
    ROS arguments) and :meth:`status` reads what it writes there
    (:mod:`truss_runtime.status`): what the supervisor learns from the process, never from
    its log. A context manager: leaving the ``with`` block stops the process.

    Parameters
    ----------
    name : str
        The process's name in reports (and in :func:`stop_run`'s result).
    package, executable : str
        What to run, as ``ros2 run PACKAGE EXECUTABLE`` (:func:`find_executable`).
    ros_args : sequence of str
        The ROS arguments, after ``--ros-args``.
    log_path : str
        The file that gets stdout and stderr.
    status_path : str, optional
        The status file the process is told to write.
    """

    def __init__(self, name: str, package: str, executable: str, ros_args: Sequence[str],
                 log_path: str, status_path: Optional[str] = None):
        self._setup(name, [find_executable(package, executable), '--ros-args', *ros_args],
                    log_path, status_path)

    @classmethod
    def from_command(cls, name: str, command: Sequence[str], log_path: str,
                     status_path: Optional[str] = None) -> 'NodeProcess':
        """Supervise ``command`` (its first item the program); not started yet.

        Parameters
        ----------
        name : str
            The process's name in reports.
        command : sequence of str
            The command line; with ``status_path`` it must take ROS arguments after
            ``--ros-args`` (added when ``command`` has none).
        log_path : str
            The file that gets stdout and stderr.
        status_path : str, optional
            The status file the process is told to write.

        Returns
        -------
        NodeProcess
            The supervisor; :meth:`start` starts the process.
        """
        proc = cls.__new__(cls)
        proc._setup(name, list(command), log_path, status_path)
        return proc

    def _setup(self, name: str, command: List[str], log_path: str,
               status_path: Optional[str]) -> None:
        self.name = name
        self.log_path = log_path
        self.status_path = status_path
        if status_path:
            if '--ros-args' not in command:
                command.append('--ros-args')
            command += ['-p', f'status_file:={status_path}']
        self.command = command
        self.process: Optional[subprocess.Popen] = None

    def __enter__(self) -> 'NodeProcess':
        return self

    def __exit__(self, *exc) -> None:
        if self.process is not None:
            self.stop()

    def start(self) -> None:
        """Start the process, stdout and stderr to the log file.

        A status file left at ``status_path`` by an earlier process is removed first.
        """
        if self.status_path and os.path.exists(self.status_path):
            os.unlink(self.status_path)
        log = open(self.log_path, 'wb')
        self.process = subprocess.Popen(self.command, stdout=log, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL,
                                        preexec_fn=die_with_parent)
        log.close()

    def poll(self) -> Optional[int]:
        """Return the exit code if the process has ended, else None.

        Returns
        -------
        int or None
            The exit code; negative for the signal that ended it.
        """
        return self.process.poll()

    def wait(self, timeout: float) -> bool:
        """Wait at most ``timeout`` seconds for the process to end by itself.

        Parameters
        ----------
        timeout : float
            Wall seconds.

        Returns
        -------
        bool
            True if the process ended.
        """
        try:
            self.process.wait(timeout)
            return True
        except subprocess.TimeoutExpired:
            return False

    def stop(self, timeout: float = 10.0) -> int:
        """Stop the process as ``ros2 launch`` does: SIGINT, then SIGTERM, then SIGKILL.

        Parameters
        ----------
        timeout : float
            Wall seconds given to each signal before the next is sent.

        Returns
        -------
        int
            The exit code (negative for the signal that ended it).
        """
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.process.poll() is not None:
                break
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        return self.process.wait()

    def status(self) -> dict:
        """Return what the process last wrote to its status file.

        Returns
        -------
        dict
            The status (:func:`truss_runtime.status.read_status`); ``{}`` before its first
            write, or without ``status_path``.
        """
        return read_status(self.status_path)

    def log_tail(self, lines: int = 15) -> str:
        """Return the last lines of the process output (for people, in reports).

        Parameters
        ----------
        lines : int
            How many lines.

        Returns
        -------
        str
            The lines, ``''`` if the log cannot be read.
        """
        try:
            with open(self.log_path, encoding='utf-8', errors='replace') as f:
                return ''.join(f.readlines()[-lines:])
        except OSError:
            return ''


def status_path_for(log_path: str) -> str:
    """Return the status file beside a process's log: ``DIR/NAME.status.json``.

    Parameters
    ----------
    log_path : str
        The log, ``DIR/NAME.log``.

    Returns
    -------
    str
        The path of the status file.
    """
    return os.path.splitext(log_path)[0] + '.status.json'


def stop_run(plant: NodeProcess, controller: NodeProcess, recorder: NodeProcess,
             lockstep: bool, others: Sequence[NodeProcess] = ()) -> Dict[str, int]:
    """Stop the processes of a run (those started) in the order that loses nothing.

    The plant first (the loop ends). Lockstep: the recorder next, while the controller is
    still there (a writer that exits first takes its unacknowledged samples with it, and the
    recorder's drain waits for the state and the answer of its ``last_step``); the
    controller last. Realtime: the controller, then the recorder, after the loop is quiet.

    Parameters
    ----------
    plant, controller, recorder : NodeProcess
        The processes of the run; one not started is skipped.
    lockstep : bool
        Whether the run is in time mode lockstep.
    others : sequence of NodeProcess
        Stopped after them (a live bridge, say).

    Returns
    -------
    dict
        The exit code of each stopped process, by name.
    """
    middle = (recorder, controller) if lockstep else (controller, recorder)
    return {p.name: p.stop() for p in (plant, *middle, *others) if p.process is not None}


def exec_moved(package: str, executable: str) -> int:
    """Replace this process with ``executable`` of ``package`` (same arguments).

    For the names a package keeps for an executable that another package now holds: the
    old name runs the new one exactly as ``ros2 run PACKAGE EXECUTABLE`` would.

    Parameters
    ----------
    package : str
        The package that holds the executable.
    executable : str
        Its name.

    Returns
    -------
    int
        2, with the reason on stderr, when the package or executable is not installed;
        otherwise it does not return.
    """
    try:
        path = find_executable(package, executable)
    except FileNotFoundError as exc:
        print(f'{executable} moved to package {package}: {exc}', file=sys.stderr)
        return 2
    os.execv(path, [path, *sys.argv[1:]])
