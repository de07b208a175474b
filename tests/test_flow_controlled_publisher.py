"""The contract's acknowledgment wait over the real middleware, in one process.

FlowControlledPublisher and wait_for_all_acked (truss_runtime.contract): the wait a writer
does before it is destroyed (plant drain, the controller's safe command, the bench replica,
replay, the plant check).
"""

import os

from conftest import spin_until
from truss_msgs.msg import TrussState
from truss_plant.parameters import ACK_TIMEOUT_DEFAULT
from truss_runtime.contract import LOOP_QOS, FlowControlledPublisher, wait_for_all_acked

TOPIC = 'flow_test/state'


def _matched_pair(node):
    """Return a flow-controlled publisher and the list its reliable subscription fills."""
    received = []
    node.create_subscription(TrussState, TOPIC, received.append, LOOP_QOS)
    pub = FlowControlledPublisher(node.create_publisher(TrussState, TOPIC, LOOP_QOS),
                                  wait=True)
    assert spin_until(node, lambda: pub.get_subscription_count() == 1, 10.0), \
        'the subscription did not match the publisher within 10 s'
    return pub, received


def test_wait_for_all_acked_returns_once_the_reader_took_every_sample(ros_node):
    pub, received = _matched_pair(ros_node)
    for step in range(20):
        assert pub.publish(TrussState(step=step))
    assert spin_until(ros_node, lambda: len(received) == 20, 10.0), \
        f'the subscription got {len(received)} of 20 states within 10 s'
    assert pub.wait_for_all_acked(10.0), 'the 20 states were not acknowledged within 10 s'
    assert [m.step for m in received] == list(range(20))


def test_with_the_project_profile_the_acknowledgment_comes_within_the_plants_ack_timeout(
        ros_node):
    """Answer the plant's exit wait within ack_timeout, with the project's Fast DDS profile.

    scripts/env.sh points Fast DDS at config/fastdds_profiles.xml (a heartbeat every 50 ms);
    with the default 3 s heartbeat the wait would run out.
    """
    profile = os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE', '')
    assert profile.endswith(os.path.join('config', 'fastdds_profiles.xml')), profile
    pub, _ = _matched_pair(ros_node)
    for step in range(5):
        assert pub.publish(TrussState(step=step))
    assert pub.wait_for_all_acked(ACK_TIMEOUT_DEFAULT), \
        f'5 states not acknowledged within {ACK_TIMEOUT_DEFAULT} s'


def test_wait_for_all_acked_with_no_time_left_answers_false_at_once(ros_node):
    """Answer False at once for 0 or a deadline already past, never wait without end.

    The controller passes what is left of its own deadline: "not known to be acknowledged"
    (a hang fails by timeout).
    """
    pub, _ = _matched_pair(ros_node)
    pub.publish(TrussState(step=0))
    assert pub.wait_for_all_acked(0.0) is False
    assert pub.wait_for_all_acked(-1.0) is False


def test_one_wait_covers_several_writers_and_a_wait_without_end(ros_node):
    """Wait for several writers with one deadline, or without end (None).

    As replay, the controller's safe command and the plant check use it.
    """
    first, received_first = _matched_pair(ros_node)
    received_second = []
    ros_node.create_subscription(TrussState, 'flow_test/second', received_second.append,
                                 LOOP_QOS)
    second = ros_node.create_publisher(TrussState, 'flow_test/second', LOOP_QOS)
    assert spin_until(ros_node, lambda: second.get_subscription_count() == 1, 10.0)
    for step in range(10):
        assert first.publish(TrussState(step=step))
        second.publish(TrussState(step=step))
    assert spin_until(ros_node, lambda: len(received_first) == len(received_second) == 10, 10.0)
    assert wait_for_all_acked([first, second], 10.0)
    assert wait_for_all_acked(second, None)
    assert wait_for_all_acked([first, second], 0.0) is False
