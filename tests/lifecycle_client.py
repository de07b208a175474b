"""Lifecycle and parameter services of a node, called with rclpy, for the tests.

What ``ros2 lifecycle get/set`` and ``ros2 param get/set`` do, on the test's own probe node
and executor: the one service client of the suite.
"""

import time

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from rcl_interfaces.srv import GetParameters, SetParameters

from conftest import report_failed_attempt

TRANSITIONS = {'configure': Transition.TRANSITION_CONFIGURE,
               'cleanup': Transition.TRANSITION_CLEANUP,
               'activate': Transition.TRANSITION_ACTIVATE,
               'deactivate': Transition.TRANSITION_DEACTIVATE,
               'shutdown': Transition.TRANSITION_UNCONFIGURED_SHUTDOWN}


ANSWER_SLICE = 3.0      # s: an idempotent query unanswered this long is sent again


def _call(ros_node, service_type, name: str, request, timeout: float,
          idempotent: bool = False):
    """Call a service once; send an idempotent request again every ANSWER_SLICE s.

    Each lost answer is reported as a RetriedAttempt. A server whose response writer has not
    matched this client's new reader within 100 ms drops the response (ros2/rmw_fastrtps#390),
    which a loaded machine makes likely; only a request that is safe to repeat is repeated.
    """
    client = ros_node.create_client(service_type, name)
    try:
        if not client.wait_for_service(timeout_sec=timeout):
            raise AssertionError(f'service {name} did not appear within {timeout:g} s')
        deadline = time.monotonic() + timeout
        attempt = 0
        while True:
            attempt += 1
            future = client.call_async(request)
            left = deadline - time.monotonic()
            ros_node.executor_for_test.spin_until_future_complete(
                future, timeout_sec=max(0.0, min(left, ANSWER_SLICE) if idempotent else left))
            if future.done():
                return future.result()
            client.remove_pending_request(future)
            if not idempotent or time.monotonic() >= deadline:
                raise AssertionError(f'service {name} did not answer within {timeout:g} s '
                                     f'({attempt} requests)')
            report_failed_attempt(name, attempt, int(timeout // ANSWER_SLICE) + 1,
                                  f'no answer within {ANSWER_SLICE:g} s')
    finally:
        ros_node.destroy_client(client)


def get_state(ros_node, node_name: str, timeout: float = 10.0) -> str:
    """Return the label of the lifecycle state of ``node_name`` ('unconfigured', ...)."""
    return _call(ros_node, GetState, f'/{node_name}/get_state', GetState.Request(),
                 timeout, idempotent=True).current_state.label


def change_state(ros_node, node_name: str, transition: str, timeout: float = 10.0) -> bool:
    """Trigger ``transition`` (a label, as ros2 lifecycle set takes); return True on success."""
    request = ChangeState.Request()
    request.transition.label = transition
    return _call(ros_node, ChangeState, f'/{node_name}/change_state', request,
                 timeout).success


def change_states(ros_node, node_names, transition: str, timeout: float = 30.0) -> dict:
    """Trigger ``transition`` on every node of ``node_names`` at once; {name: success}.

    The requests go out together and are answered in any order, so that many nodes take a
    transition in the time of one. A node whose answer did not come within ``timeout``
    seconds has None (an answer can be lost, ros2/rmw_fastrtps#390, see ``_call``; the
    request was not): the caller learns from its status file what it did.
    """
    clients = {name: ros_node.create_client(ChangeState, f'/{name}/change_state')
               for name in node_names}
    try:
        deadline = time.monotonic() + timeout
        futures = {}
        for name, client in clients.items():
            if not client.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
                raise AssertionError(f'service /{name}/change_state did not appear within '
                                     f'{timeout:g} s')
            request = ChangeState.Request()
            request.transition.label = transition
            futures[name] = client.call_async(request)
        while not all(f.done() for f in futures.values()) and time.monotonic() < deadline:
            ros_node.executor_for_test.spin_once(timeout_sec=0.05)
        for name, future in futures.items():
            if not future.done():
                report_failed_attempt(f'/{name}/change_state', 1, 1, f'no answer within '
                                      f'{timeout:g} s')
        return {name: f.result().success if f.done() else None
                for name, f in futures.items()}
    finally:
        for client in clients.values():
            ros_node.destroy_client(client)


def available_transitions(ros_node, node_name: str, timeout: float = 10.0) -> list:
    """Return the labels of the transitions available from the current state."""
    response = _call(ros_node, GetAvailableTransitions,
                     f'/{node_name}/get_available_transitions',
                     GetAvailableTransitions.Request(), timeout, idempotent=True)
    return [t.transition.label for t in response.available_transitions]


def set_parameters(ros_node, node_name: str, parameters, timeout: float = 10.0) -> list:
    """SetParameters on ``node_name`` (rclpy Parameter objects); the results."""
    request = SetParameters.Request(parameters=[p.to_parameter_msg() for p in parameters])
    return _call(ros_node, SetParameters, f'/{node_name}/set_parameters', request,
                 timeout).results


def get_parameters(ros_node, node_name: str, names, timeout: float = 10.0) -> list:
    """Return the ``rcl_interfaces/ParameterValue`` of each of ``names`` on ``node_name``."""
    request = GetParameters.Request(names=list(names))
    return _call(ros_node, GetParameters, f'/{node_name}/get_parameters', request, timeout,
                 idempotent=True).values
