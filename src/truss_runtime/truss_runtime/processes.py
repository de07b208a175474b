"""Start installed ROS 2 executables as ``ros2 run`` does, and stop them as ``ros2 launch`` does.

``ros2 run PKG EXE`` resolves ``<prefix of PKG>/lib/PKG/EXE`` through the ament index;
``ros2 launch`` stops its processes with SIGINT, then escalates to SIGTERM and SIGKILL.
"""

import os
import signal
import subprocess
import sys
from typing import Dict, List, Optional, Sequence

from ament_index_python.packages import PackageNotFoundError, get_package_prefix


def find_executable(package: str, executable: str) -> str:
    """Path of ``executable`` of ``package``, as ``ros2 run`` finds it."""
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
    """One node as its own process, its output in a log file."""

    def __init__(self, name: str, package: str, executable: str, ros_args: List[str],
                 log_path: str):
        self.name = name
        self.command = [find_executable(package, executable), '--ros-args', *ros_args]
        self.log_path = log_path
        self.process: Optional[subprocess.Popen] = None

    def start(self) -> None:
        """Start the process (stdout and stderr to the log file)."""
        log = open(self.log_path, 'wb')
        self.process = subprocess.Popen(self.command, stdout=log, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL,
                                        preexec_fn=die_with_parent)
        log.close()

    def poll(self) -> Optional[int]:
        """Exit code if the process has ended, else None."""
        return self.process.poll()

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then SIGTERM, then SIGKILL, each after ``timeout`` seconds; the exit code."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.process.poll() is not None:
                break
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        return self.process.wait()

    def last_line_with(self, marker: str) -> str:
        """The text after ``marker`` on the last log line that has it ('' if none yet)."""
        found = ''
        try:
            with open(self.log_path, encoding='utf-8', errors='replace') as f:
                for line in f:
                    if marker in line:
                        found = line.split(marker, 1)[1].strip()
        except OSError:
            pass
        return found

    def log_tail(self, lines: int = 15) -> str:
        """The last lines of the process output."""
        try:
            with open(self.log_path, encoding='utf-8', errors='replace') as f:
                return ''.join(f.readlines()[-lines:])
        except OSError:
            return ''


def stop_run(plant: NodeProcess, controller: NodeProcess, recorder: NodeProcess,
             lockstep: bool, others: Sequence[NodeProcess] = ()) -> Dict[str, int]:
    """Stop the processes of a run (those started) in the order that loses nothing; the exit
    code of each by name.

    The plant first (the loop ends). Lockstep: the recorder next, while the controller is
    still there: a writer that exits first takes its unacknowledged samples with it (a
    controller stopped before the recorder left 1,710 of 2,400 commands recorded on a loaded
    machine), and the recorder's drain waits for the state and the answer of its
    ``last_step``; the controller last. Realtime: the controller, then the recorder, after
    the loop is quiet. ``others`` (a live bridge, say) after them.
    """
    middle = (recorder, controller) if lockstep else (controller, recorder)
    return {p.name: p.stop() for p in (plant, *middle, *others) if p.process is not None}


def exec_moved(package: str, executable: str) -> int:
    """Replace this process with ``executable`` of ``package`` (same arguments).

    For the names an older package keeps after an executable moved to a new home: the old
    name runs the new one exactly as ``ros2 run PACKAGE EXECUTABLE`` would. Returns 2, with
    the reason on stderr, only when the new home is not installed.
    """
    try:
        path = find_executable(package, executable)
    except FileNotFoundError as exc:
        print(f'{executable} moved to package {package}: {exc}', file=sys.stderr)
        return 2
    os.execv(path, [path, *sys.argv[1:]])
