"""The live view against hostile clients: garbage, storms, a page of another site, drops.

Nothing crashes, deadlocks or holds up the relay; what is refused is refused with the reason;
what can be counted (the bridge's refusals, the SDK's closed connections, refused handshakes
and full outboxes) is counted on /diagnostics; parameter writes are off unless allowed. The
hostile clients are built by hand (tests/raw_websocket.py), the well-behaved one is
Foxglove's own client (tests/live_client).
"""

import logging
import os
import subprocess
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import foxglove
from lifecycle_client import get_parameters
import pytest
from raw_websocket import BINARY, RawWebSocket, frame, text
from test_live_bridge import REALTIME, STATE, live_address, live_client, wait_for_status

from conftest import spin_until, wait_for
from truss_live import sdk_log
from truss_live.live_bridge import stop_server
from truss_live.parameter_bridge import WRITES_OFF
from truss_recording import mcap_format
from truss_runtime import contract

LAMBDA = '/fuzzy_fl_controller.lambda'
STORM = 1000                     # subscribe/unsubscribe pairs of the storm


@pytest.fixture
def default_loop(node_processes):
    """Start a live_bridge with its defaults (port 0), the realtime plant and controller."""
    bridge = node_processes('truss_live', 'live_bridge', '-p', 'port:=0',
                            '-p', 'parameter_timeout:=10.0')
    node_processes('fuzzy_fl_controller', 'controller_node', *REALTIME)
    node_processes('truss_plant', 'plant_node', *REALTIME)
    return live_address(bridge), bridge


class StateWatcher(threading.Thread):
    """A well-behaved subscriber of the state: (arrival time, step) of each message."""

    def __init__(self, url: str):
        super().__init__(daemon=True)
        self.ws = RawWebSocket(url)
        channels = self.ws.wait_for(lambda m: m.get('op') == 'advertise' and any(
            c['topic'] == STATE for c in m['channels']), f'{STATE} advertised')['channels']
        state = next(c['id'] for c in channels if c['topic'] == STATE)
        self.ws.send(text({'op': 'subscribe', 'subscriptions': [{'id': 1, 'channelId': state}]}))
        self.store = mcap_format.truss_typestore()
        self.received = []
        self.running = True
        self.error = None             # why it stopped before it was told to

    def run(self) -> None:
        self.ws.sock.settimeout(5.0)
        try:
            while self.running:
                opcode, payload = self.ws.receive()
                if opcode == BINARY and payload[0] == 1:    # message data: id, log time, CDR
                    message = self.store.deserialize_cdr(payload[13:],
                                                         'truss_msgs/msg/TrussState')
                    self.received.append((time.monotonic(), message.step))
        except OSError as exc:                  # timeout, or the bridge closed the connection
            self.error = exc


def _ops(*messages):
    return b''.join(m if isinstance(m, bytes) else text(m) for m in messages)


def test_hostile_clients_are_refused_counted_and_the_relay_goes_on(default_loop, ros_node):
    url, bridge = default_loop
    diagnostics = []
    ros_node.create_subscription(DiagnosticArray, contract.DIAGNOSTICS.name,
                                 diagnostics.append, contract.DIAGNOSTICS.qos)
    watcher = StateWatcher(url)
    watcher.start()
    wait_for(lambda: watcher.received, 30.0, 'a first state reached the well-behaved client')
    start = time.monotonic()
    # a page of another site, through the user's browser: its Origin is not checked (the SDK
    # has no hook for it), but its parameter write is refused, with the reason sent back
    evil = RawWebSocket(url, origin='https://evil.example')
    assert evil.status == 101
    info = evil.wait_for(lambda m: m.get('op') == 'serverInfo', 'serverInfo')
    assert 'parameters' in info['capabilities']
    # the bridge advertises its channels as their topics appear, in one or more messages
    evil.wait_for(lambda m: m.get('op') == 'advertise' and any(
        c['topic'] == contract.DIAGNOSTICS.resolve() for c in m['channels']),
        'the advertisement of /diagnostics')
    channels = {c['topic']: c['id'] for m in evil.messages if m.get('op') == 'advertise'
                for c in m['channels']}
    evil.send(text({'op': 'setParameters', 'id': 'evil',
                    'parameters': [{'name': LAMBDA, 'value': 0.9}]}))
    reply = evil.wait_for(lambda m: m.get('op') == 'parameterValues' and m.get('id') == 'evil',
                          'the answer to the parameter write')
    assert reply['parameters'] == [{'name': LAMBDA, 'value': 0.6, 'type': 'float64'}]
    refusal = evil.wait_for(lambda m: m.get('op') == 'status', 'a status')
    assert (refusal['level'], refusal['message']) == (
        2, f'Setting parameter {LAMBDA} failed: {WRITES_OFF}')
    # garbage: 6 refused by the SDK, each answered with an error status (not counted:
    # truss_live.sdk_log), 2 ignored
    state, diagnostics_channel = channels[STATE], channels[contract.DIAGNOSTICS.resolve()]
    evil.send(_ops('{not json', {'op': 'nope'}, frame(BINARY, b'\x99junk'), frame(BINARY),
                   {'op': 'subscribeConnectionGraph'},
                   {'op': 'subscribe', 'subscriptions': [{'id': 1, 'channelId': 999999}]},
                   {'op': 'subscribe', 'subscriptions': [{'id': 2, 'channelId': state}]},
                   {'op': 'subscribe', 'subscriptions': [{'id': 3, 'channelId': state}]},
                   {'op': 'subscribe',
                    'subscriptions': [{'id': 2, 'channelId': diagnostics_channel}]},
                   {'op': 'unsubscribe', 'subscriptionIds': [2]}))
    # a storm of subscriptions, then a request whose answer says all was handled before it
    evil.send(_ops(*[m for i in range(STORM) for m in (
        {'op': 'subscribe', 'subscriptions': [{'id': 10 + i, 'channelId': state}]},
        {'op': 'unsubscribe', 'subscriptionIds': [10 + i]})],
        {'op': 'getParameters', 'parameterNames': [LAMBDA], 'id': 'sync'}))
    evil.wait_for(lambda m: m.get('op') == 'parameterValues' and m.get('id') == 'sync',
                  'the answer after the storm', timeout=30)
    errors = [m['message'] for m in evil.messages if m.get('op') == 'status'
              and m['level'] == 2][1:]
    assert len(errors) == 6 and errors[0].startswith('Invalid message'), errors
    # frames that break the WebSocket protocol close their connection
    for bad in (frame(0x3, b'x'), frame(0x1, length=1 << 40)):     # no such opcode; 1 TiB
        broken = RawWebSocket(url)
        broken.send(bad)
        assert broken.closed_by_server(), bad
    # handshakes without the SDK's subprotocol are refused, and a plain HTTP request
    for protocols in (('foxglove.websocket.v1',), None):
        assert RawWebSocket(url, protocols=protocols).status == 400
    assert RawWebSocket(url, request=b'GET / HTTP/1.1\r\nHost: x\r\n\r\n').status == 0
    end = time.monotonic()
    counted = {'client_connections': 4, 'client_protocol_errors': 2, 'handshakes_refused': 3,
               'parameter_sets_refused': 1, 'parameter_requests_failed': 0}

    def bridge_status():
        found = [s for m in diagnostics for s in m.status if s.name == '/live_bridge']
        return found[-1] if found else None

    def counts():
        status = bridge_status()
        values = {kv.key: kv.value for kv in status.values} if status else {}
        return {k: int(values[k]) if k in values else None for k in counted}
    assert spin_until(ros_node, lambda: counts() == counted, 10.0), counts()
    assert bridge_status().level == DiagnosticStatus.WARN
    lost = int({kv.key: kv.value for kv in bridge_status().values}['lost_before_bridge'])
    wait_for_status(bridge, lambda s: s.get('unsubscriptions', {}).get(STATE, 0) >= STORM + 1,
                    'counted the storm')
    # the controller kept its lambda; a well-behaved client is served as before
    (lambda_,) = get_parameters(ros_node, 'fuzzy_fl_controller', ['lambda'])
    assert lambda_.double_value == 0.6
    with open(bridge.log_path, encoding='utf-8') as f:        # who can reach it, for people
        log = f.read()
    assert 'reachable from this machine only' in log and 'set those parameters' not in log
    code, result, stderr = live_client('params', url, '--get', LAMBDA)
    assert code == 0, stderr
    assert result['get']['values'] == {LAMBDA: 0.6}
    # the watcher got, in order, every state the bridge got (a loaded machine may make it
    # lose some before they reach it: best effort, counted), all along
    watcher.running = False
    watcher.join(timeout=10)
    assert watcher.error is None, watcher.error
    steps = [step for t, step in watcher.received if t <= end]
    assert steps == sorted(set(steps)), 'the states came out of order'
    assert steps[-1] - steps[0] + 1 - len(steps) <= lost, \
        f'states were dropped past the bridge: {lost} lost before it'
    during = [t for t, _ in watcher.received if start <= t <= end]
    arrivals = [start] + during + [end]
    assert during and max(b - a for a, b in zip(arrivals, arrivals[1:])) < 2.0, \
        'the relay stalled'
    evil.close()


def _send_queue(local_port: int, remote_port: int) -> int:
    """Return the bytes queued in this machine's TCP socket local_port -> remote_port."""
    with open('/proc/net/tcp', encoding='ascii') as f:
        for line in f.read().splitlines()[1:]:
            fields = line.split()
            if (int(fields[1].split(':')[1], 16), int(fields[2].split(':')[1], 16)) == \
                    (local_port, remote_port):
                return int(fields[4].split(':')[0], 16)
    return 0


def _fill_the_send_queue(channel, local_port: int, remote_port: int) -> int:
    """Log 64 KiB messages until the server's socket to a stalled client stays full.

    Returns the bytes queued in that socket once they stayed the same for three looks 50 ms
    apart (0 if that did not happen within 30 s).
    """
    last, same, deadline = -1, 0, time.monotonic() + 30
    while same < 3 and time.monotonic() < deadline:
        for _ in range(16):
            channel.log(b'x' * 65536)
        time.sleep(0.05)
        queued = _send_queue(local_port, remote_port)
        same = same + 1 if queued == last and queued > 0 else 0
        last = queued
    return last if same == 3 else 0


def test_a_full_outbox_is_counted_and_does_not_hold_up_the_stop():
    """Check the count of the SDK's outbox reports, and the stop, on a server of this process.

    A client that subscribed and never reads; a backlog of 16 messages of 64 KiB fills at
    once, and the SDK logs its (throttled) report: counted, flagged and logged. Once its
    socket's buffers are full too, the server's stop would wait for it for ever: the bridge's
    stop gives up after its wait.
    """
    counters, logged = {}, []
    handler = sdk_log.SdkLogCounter(counters, threading.Lock(),
                                    lambda warn, line: logged.append((warn, line)))
    sdk_log.install(handler)
    context = foxglove.Context()
    server = foxglove.start_server(host='127.0.0.1', port=0, context=context,
                                   message_backlog_size=16)
    stalled = stopping = None
    try:
        channel = foxglove.Channel('/big', message_encoding='cdr', context=context,
                                   schema=foxglove.Schema(name='Big', encoding='ros2msg',
                                                          data=b'uint8[] data'))
        stalled = RawWebSocket(f'ws://127.0.0.1:{server.port}')
        (advertised,) = stalled.wait_for(lambda m: m.get('op') == 'advertise',
                                         'advertise')['channels']
        stalled.send(text({'op': 'subscribe',
                           'subscriptions': [{'id': 1, 'channelId': advertised['id']}]}))
        deadline = time.monotonic() + 10
        while not channel.has_sinks() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert (counters[sdk_log.DROPS_KEY], counters[sdk_log.DROPS_FLAG]) == (0, False)
        queued = _fill_the_send_queue(channel, server.port, stalled.sock.getsockname()[1])
        assert queued > 0, 'the server never filled its socket to the client'
        assert (counters[sdk_log.DROPS_KEY], counters[sdk_log.DROPS_FLAG]) == (1, True)
        assert [(warn, line.split(' 127.0.0.1:')[0]) for warn, line in logged] == [
            (False, 'foxglove-sdk: Registered client'),
            (True, 'foxglove-sdk: outbox for client')]
        assert counters['client_connections'] == 1
        asked = time.monotonic()
        stopping = stop_server(server, wait=0.5)
        assert time.monotonic() - asked < 10.0, 'the stop waited for the stalled client'
        assert stopping.is_alive(), 'the SDK did not wait for the stalled client'
    finally:
        if stalled is not None:
            stalled.close()                              # now the stop ends
        if stopping is None:
            server.stop()
        else:
            stopping.join(10.0)
        logging.getLogger(sdk_log.SDK_LOGGER).removeHandler(handler)
    assert not stopping.is_alive(), 'the stop did not end once the client was gone'


def test_the_sdk_log_is_passed_on_once_per_period_with_the_number_left_out():
    counters, logged = {}, []
    handler = sdk_log.SdkLogCounter(counters, threading.Lock(),
                                    lambda warn, line: logged.append(line), period=0.05)
    logger = logging.getLogger('foxglove.websocket.connected_client.poller.test')
    logger.addHandler(handler)
    logger.propagate = False
    try:
        for _ in range(3):
            logger.error('Error receiving from client 127.0.0.1:1: Space limit exceeded')
        logger.info('Connection closed by client 127.0.0.1:1')     # neither: not logged
        time.sleep(0.06)
        logger.error('Error receiving from client 127.0.0.1:2: invalid opcode: 3')
    finally:
        logger.removeHandler(handler)
    assert counters['client_protocol_errors'] == 4
    assert logged == [
        'foxglove-sdk: Error receiving from client 127.0.0.1:1: Space limit exceeded',
        'foxglove-sdk: Error receiving from client 127.0.0.1:2: invalid opcode: 3 (2 more like '
        'it since the last one logged)']


PROBE = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'sdk_lock_probe.py')


def test_refusals_the_sdk_logs_under_a_lock_never_deadlock_the_relay():
    """Check the SDK's log filter against the client traffic that deadlocks the SDK's default.

    A server configured as the bridge configures it, in a process of its own (a deadlock
    would hang it): a client floods it with subscriptions of an unknown channel and second
    subscriptions of a channel, while the process logs on one channel and opens and closes
    others, for half a second.
    """
    result = subprocess.run([sys.executable, PROBE, '0.5'], capture_output=True, text=True,
                            timeout=30)
    assert result.returncode == 0, result.stderr
    assert int(result.stdout.split()[-1]) > 0
