"""Faults survived: signals mid-callback, killed processes, bad messages (issue 5)."""

import time

from conftest import PAPER_YAML, spin_until


def test_sigint_while_messages_flood_in_exits_cleanly(ros_node, node_processes):
    """A signal arriving inside a subscription's message conversion must not crash the node.

    SIGINT used to raise KeyboardInterrupt inside rclpy's C conversion of a TrussState, which
    surfaced as a RuntimeError and exit code 1 (seen once in CI). Five controllers, each
    stopped while a few thousand states per second arrive, must all exit with 0.
    """
    from truss_msgs.msg import TrussState
    from truss_plant.ros_interface import LOOP_QOS, STATE_TOPIC
    state_pub = ros_node.create_publisher(TrussState, STATE_TOPIC, LOOP_QOS)
    for trial in range(5):
        proc = node_processes('fuzzy_fl_controller', 'controller_node', '--params-file',
                              PAPER_YAML, '-p', 'time_mode:=realtime',
                              name=f'controller_{trial}')
        assert spin_until(ros_node, lambda: state_pub.get_subscription_count() > 0, 15.0)
        step = 0
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            for _ in range(50):
                step += 1
                state_pub.publish(TrussState(step=step, x=0.3, x_dot=0.0))
            ros_node.executor_for_test.spin_once(timeout_sec=0.0)
        code = proc.stop()
        assert code == 0, f'trial {trial}: exit {code}\n{proc.log_tail()}'
        assert spin_until(ros_node, lambda: state_pub.get_subscription_count() == 0, 10.0)
