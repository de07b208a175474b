"""Blank every log message of the process it runs in: the rewording test's placeholder.

On ``PYTHONPATH``, Python imports this module at the start of every process
(``sitecustomize``): the nodes, the runner, the bench and their children. In each one,

* every message logged through rclpy (``node.get_logger().info(...)`` and the others)
  reaches rcutils as ``LOG``: the text is replaced where rclpy hands it to its C logger, so
  its severity, logger name, throttling and output format stay rclpy's own;
* in ``truss_device`` (no rclpy: it prints), every line printed is ``LOG``;
* with ``TRUSS_REWORDING_FAIL_CONTROL_AFTER=N``, a ``controller_node`` runs the control law
  of tests/failing_controller.py, which raises at its (N + 1)-th step: a controller fault in
  a run started by the runner.

Production code is not touched: whatever still works under this module learns nothing from
log text.
"""

import builtins
import importlib.util
import os
import sys

PLACEHOLDER = 'LOG'
TESTS = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _blank_rclpy_logging() -> None:
    try:
        from rclpy.impl import rcutils_logger
    except ImportError:          # a process without ROS on its path logs nothing through it
        return
    real = rcutils_logger._rclpy

    class Blanked:
        """rclpy's C extension, whose logging call gets the placeholder for the message."""

        def __getattr__(self, name):
            return getattr(real, name)

        @staticmethod
        def rclpy_logging_rcutils_log(severity, name, message, *where):
            return real.rclpy_logging_rcutils_log(severity, name, PLACEHOLDER, *where)

    rcutils_logger._rclpy = Blanked()


def _blank_prints() -> None:
    real_print = builtins.print

    def blank(*args, file=None, flush=False, **kwargs):
        real_print(PLACEHOLDER, file=file, flush=flush)

    builtins.print = blank


def _failing_control_law(fail_after: int) -> None:
    spec = importlib.util.spec_from_file_location(
        'failing_controller', os.path.join(TESTS, 'failing_controller.py'))
    failing = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(failing)
    from fuzzy_fl_controller import controller_node
    io_log = open(os.devnull, 'w', encoding='utf-8')
    controller_node.FuzzyFLControllerNode = (
        lambda: failing.FailingControllerNode(fail_after, io_log))


_blank_rclpy_logging()
_program = os.path.basename(sys.argv[0]) if sys.argv else ''
if _program == 'truss_device':
    _blank_prints()
if _program == 'controller_node' and os.environ.get('TRUSS_REWORDING_FAIL_CONTROL_AFTER'):
    _failing_control_law(int(os.environ['TRUSS_REWORDING_FAIL_CONTROL_AFTER']))
