"""Lifecycle services of a managed node, called with rclpy (lifecycle_msgs), for the tests.

What ``ros2 lifecycle get/set`` does, on the test's own probe node and executor.
"""

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState

TRANSITIONS = {'configure': Transition.TRANSITION_CONFIGURE,
               'cleanup': Transition.TRANSITION_CLEANUP,
               'activate': Transition.TRANSITION_ACTIVATE,
               'deactivate': Transition.TRANSITION_DEACTIVATE,
               'shutdown': Transition.TRANSITION_UNCONFIGURED_SHUTDOWN}


def _call(ros_node, service_type, name: str, request, timeout: float):
    client = ros_node.create_client(service_type, name)
    try:
        if not client.wait_for_service(timeout_sec=timeout):
            raise AssertionError(f'service {name} did not appear within {timeout:g} s')
        future = client.call_async(request)
        ros_node.executor_for_test.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            raise AssertionError(f'service {name} did not answer within {timeout:g} s')
        return future.result()
    finally:
        ros_node.destroy_client(client)


def get_state(ros_node, node_name: str, timeout: float = 10.0) -> str:
    """Label of the lifecycle state of ``node_name`` ('unconfigured', 'active', ...)."""
    return _call(ros_node, GetState, f'/{node_name}/get_state', GetState.Request(),
                 timeout).current_state.label


def change_state(ros_node, node_name: str, transition: str, timeout: float = 10.0) -> bool:
    """Trigger ``transition`` (a label, as ros2 lifecycle set takes); True on success."""
    request = ChangeState.Request()
    request.transition.label = transition
    return _call(ros_node, ChangeState, f'/{node_name}/change_state', request,
                 timeout).success


def available_transitions(ros_node, node_name: str, timeout: float = 10.0) -> list:
    """Labels of the transitions available from the current state."""
    response = _call(ros_node, GetAvailableTransitions,
                     f'/{node_name}/get_available_transitions',
                     GetAvailableTransitions.Request(), timeout)
    return [t.transition.label for t in response.available_transitions]


def set_parameters(ros_node, node_name: str, parameters, timeout: float = 10.0) -> list:
    """SetParameters on ``node_name`` (rclpy Parameter objects); the results."""
    from rcl_interfaces.srv import SetParameters
    request = SetParameters.Request(parameters=[p.to_parameter_msg() for p in parameters])
    return _call(ros_node, SetParameters, f'/{node_name}/set_parameters', request,
                 timeout).results
