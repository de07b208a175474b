"""Shared fixtures for the multi-process ROS tests (run them through scripts/test)."""

import os
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER_YAML = os.path.join(ROOT, 'config', 'paper.yaml')


@pytest.fixture
def ros_node():
    """An rclpy node in a private context, with an executor; shut down after the test."""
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


def spin_until(node, predicate, timeout: float) -> bool:
    """Spin the node's executor until ``predicate()`` or ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        node.executor_for_test.spin_once(timeout_sec=0.05)
    return predicate()


@pytest.fixture
def node_processes(tmp_path):
    """Start installed node executables; on teardown stop them and check a clean exit.

    A test that kills a process on purpose sets its ``expected_exit_code``.
    """
    from fuzzy_fl_controller.tools.processes import NodeProcess
    started = []

    def start(package, executable, *ros_args, name=None):
        proc = NodeProcess(name or executable, package, executable, list(ros_args),
                           str(tmp_path / f'{name or executable}.log'))
        proc.start()
        started.append(proc)
        return proc

    yield start
    codes = {p.name: p.stop() for p in started}
    for p in started:
        expected = getattr(p, 'expected_exit_code', 0)
        assert codes[p.name] == expected, \
            f'{p.name} exited with {codes[p.name]}:\n{p.log_tail()}'
