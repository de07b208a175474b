"""Blanked logs, for the rewording checks: every log message of the children replaced.

A child process whose PYTHONPATH starts with :data:`SITECUSTOMIZE_DIR` runs
tests/rewording/sitecustomize.py, which replaces the text of every message the nodes log
(through rclpy, and truss_device's prints) with :data:`PLACEHOLDER`, without touching
production code. The ``blanked`` fixture (conftest.py) sets that PYTHONPATH for a test.
"""

import os
from pathlib import Path
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SITECUSTOMIZE_DIR = os.path.join(ROOT, 'tests', 'rewording')
PLACEHOLDER = 'LOG'
# an rclpy log line: [SEVERITY] [time] [logger]: message
ROS_LOG_LINE = re.compile(r'^\[(?:DEBUG|INFO|WARN|ERROR|FATAL)\] \[[\d.]+\] \[[^\]]*\]: (.*)$')


def blanked_pythonpath() -> str:
    """Return the PYTHONPATH that blanks the log messages of a child process."""
    path = os.environ.get('PYTHONPATH', '')
    return SITECUSTOMIZE_DIR + (os.pathsep + path if path else '')


def assert_blanked(log_path) -> None:
    """Fail unless the node log at ``log_path`` has messages and each one is the placeholder.

    A prefix would not prove the blanking (parsers match substrings): the whole text goes.
    """
    text = Path(log_path).read_text(encoding='utf-8', errors='replace')
    messages = [m.group(1) for m in map(ROS_LOG_LINE.match, text.splitlines()) if m]
    assert messages, f'{log_path}: no log message at all:\n{text}'
    assert set(messages) == {PLACEHOLDER}, f'{log_path}: not blanked:\n{text}'
