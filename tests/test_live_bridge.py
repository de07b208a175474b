"""The Foxglove live view: live_bridge against a Foxglove protocol client nobody here wrote.

The client is tests/live_client (``@foxglove/ws-protocol``, ``@foxglove/rosmsg2-serialization``,
installed by scripts/setup with ``npm ci``), run by Node.js.
"""

import json
import os
import re
import shutil
import subprocess
import time

from lifecycle_client import get_parameters, set_parameters
import pytest

from conftest import PAPER_YAML, ROOT, spin_until, start_experiment, wait_for
from fuzzy_fl_controller.parameters import controller_node_params
from truss_recording import mcap_format
from truss_runtime import contract
from truss_runtime.params import ParameterError
from truss_runtime.processes import status_path_for
from truss_runtime.status import read_status
from truss_studies.scenario import load_scenario

CLIENT_DIR = os.path.join(ROOT, 'tests', 'live_client')

# the channel names: the contract's topics resolved in the default namespace (the nodes')
STATE, CLOCK, DIAGNOSTICS = (t.resolve() for t in (contract.STATE, contract.CLOCK,
                                                   contract.DIAGNOSTICS))
LIVE_CHANNEL_TYPES = {t.resolve(): t.type_name for t in contract.TOPICS}
REALTIME = ('--params-file', PAPER_YAML, '-p', 'time_mode:=realtime')


def live_client(*args, timeout=60):
    """Run the JS client; (exit code, its JSON result or None, stderr)."""
    node = shutil.which('node')
    assert node, 'Node.js (node) is not on PATH: the live view test client needs it'
    assert os.path.isdir(os.path.join(CLIENT_DIR, 'node_modules', '@foxglove', 'ws-protocol')), \
        'tests/live_client is not installed: run scripts/setup (it runs npm ci there)'
    result = subprocess.run([node, os.path.join(CLIENT_DIR, 'live_client.mjs'), *args],
                            capture_output=True, text=True, timeout=timeout, cwd=CLIENT_DIR)
    lines = result.stdout.strip().splitlines()
    return result.returncode, (json.loads(lines[-1]) if lines else None), result.stderr


def wait_for_status(proc, value_of, what: str, timeout: float = 30.0):
    """Return the first true ``value_of(status)`` of the process's status file, waiting."""
    deadline = time.monotonic() + timeout
    while True:
        value = value_of(proc.status())
        if value:
            return value
        assert proc.poll() is None, f'{proc.name} exited:\n{proc.log_tail()}'
        assert time.monotonic() < deadline, \
            f'{proc.name} never {what}: {proc.status()}\n{proc.log_tail()}'
        time.sleep(0.05)


def live_address(bridge) -> str:
    """Return the bridge's WebSocket URL, once it serves (its status file's address)."""
    return wait_for_status(bridge, lambda status: status.get('address'), 'served')


@pytest.fixture
def live_loop(node_processes):
    """Realtime plant and controller of the paper case, and a live_bridge on a free port.

    The bridge lets its clients set parameters (allow_parameter_writes).
    """
    # parameter_timeout 10 s: on a loaded machine the bridge may discover the controller's
    # parameter services later than 2 s (the default) after the controller offers them
    bridge = node_processes('truss_live', 'live_bridge', '-p', 'port:=0',
                            '-p', 'parameter_timeout:=10.0',
                            '-p', 'allow_parameter_writes:=true')
    url = live_address(bridge)
    controller = node_processes('fuzzy_fl_controller', 'controller_node', *REALTIME)
    node_processes('truss_plant', 'plant_node', *REALTIME)
    wait_for_status(controller, lambda status: status.get('lifecycle_state') == 'active',
                    'became active')                   # its parameter services are up
    return url, bridge, controller


def nominal_state_rate() -> float:
    """States per wall second of the realtime plant: 1 / (h seconds_per_tau)."""
    plant, _, tree = load_scenario(PAPER_YAML, [])
    seconds_per_tau = tree['/**']['seconds_per_tau']
    return 1.0 / (plant.step_size * seconds_per_tau)


def test_client_lists_the_channels_decodes_the_state_and_sees_the_nominal_rate(live_loop):
    url, bridge, _ = live_loop
    nominal = nominal_state_rate()
    code, result, stderr = live_client('stream', url, STATE, '--seconds', '5',
                                       '--nominal-rate', repr(nominal), '--tolerance', '0.05')
    assert code == 0, (stderr, result and {k: result[k] for k in ('received', 'step_gaps')},
                       bridge.log_tail())
    channels = {c['topic']: c for c in result['channels']}
    assert set(channels) == set(LIVE_CHANNEL_TYPES)
    store = mcap_format.truss_typestore()
    for topic, msgtype in LIVE_CHANNEL_TYPES.items():
        assert channels[topic]['schemaName'] == msgtype
        assert (channels[topic]['encoding'], channels[topic]['schemaEncoding']) == \
            ('cdr', 'ros2msg')
    assert result['schema'] == mcap_format.schema_text(store, 'truss_msgs/msg/TrussState')
    first, last = result['first'], result['last']
    assert set(first) == {'header', 'step', 'tau', 'x', 'x_dot', 'force', 'command_requested'}
    assert last['step'] - first['step'] >= 0.9 * 5 * nominal
    plant, _, _ = load_scenario(PAPER_YAML, [])
    assert last['tau'] == pytest.approx(last['step'] * plant.step_size, rel=1e-12)
    assert result['received'] == pytest.approx(5 * nominal, rel=0.05)
    assert result['after_unsubscribe'] == 0          # the unsubscribe was honoured
    wait_for_status(bridge, lambda status: status.get('unsubscriptions', {}).get(STATE),
                    f'saw the client unsubscribe {STATE}')


def _refusal(name: str, value) -> str:
    """Return the reason the controller gives for ``value`` (its ParamSpec's error text)."""
    spec = next(s for s in controller_node_params() if s.name == name)
    with pytest.raises(ParameterError) as refused:
        spec.coerce(value)
    return str(refused.value)


def test_parameters_are_got_and_set_through_the_connection(live_loop, ros_node):
    url, bridge, _ = live_loop
    prefix = '/fuzzy_fl_controller.'
    code, result, stderr = live_client(
        'params', url, '--get', prefix + 'lambda', '--get', prefix + 'mode',
        '--set', prefix + 'lambda=0.8', '--set', prefix + 'lambda=1',
        '--set', prefix + 'mode="fl"', '--set', prefix + 'lambda=-1',
        '--set', prefix + 'mode=5', '--set', prefix + 'x_desired=[0.5, 0]',
        '--set', prefix + 'state_bounds=[-2, 2, -20, 20]')
    assert code == 0, stderr
    assert 'parameters' in result['capabilities']
    assert result['get']['values'] == {prefix + 'lambda': 0.6, prefix + 'mode': 'fuzzy'}
    assert result['get']['types'][prefix + 'lambda'] == 'float64'
    good_lambda, whole_lambda, good_mode, bad_lambda, bad_mode, read_only, bounds = \
        result['set']
    for accepted, value in ((good_lambda, 0.8), (whole_lambda, 1.0), (good_mode, 'fl'),
                            (bounds, [-2.0, 2.0, -20.0, 20.0])):
        assert accepted['values'] == {accepted['name']: value}
        assert accepted['statuses'] == []
    assert bounds['types'] == {bounds['name']: 'float64_array'}   # whole numbers, still doubles
    for refused, kept, reason in (
            (bad_lambda, 1.0, _refusal('lambda', -1.0)),
            (bad_mode, 'fl', _refusal('mode', 5)),
            (read_only, [0.68, 0.0], "parameter 'x_desired' needs a reconfiguration: "
                                     'refused while the node is active (deactivate and '
                                     'cleanup first)')):
        assert refused['values'] == {refused['name']: kept}
        assert [s['message'] for s in refused['statuses']] == \
            [f"Setting parameter {refused['name']} failed: {reason}"]
        assert refused['statuses'][0]['level'] == 2          # error
    # the controller itself holds the accepted values
    lambda_, mode, state_bounds = get_parameters(ros_node, 'fuzzy_fl_controller',
                                                 ['lambda', 'mode', 'state_bounds'])
    assert (lambda_.double_value, mode.string_value) == (1.0, 'fl')
    assert list(state_bounds.double_array_value) == [-2.0, 2.0, -20.0, 20.0]
    wait_for_status(bridge, lambda status: status.get('counters', {}).get(
        'parameter_sets_refused') == 3, 'counted the three refused changes')


def test_a_stalled_client_does_not_hold_up_a_lockstep_run(tmp_path):
    """Check that a client that stopped reading does not hold up a lockstep run.

    run_experiment --live: a client that subscribed everything and stopped reading; the
    lockstep run still ends with every state and command recorded.
    """
    node = shutil.which('node')
    assert node, 'Node.js (node) is not on PATH: the live view test client needs it'
    run = start_experiment(tmp_path, periods=10, live=0, timeout=300)
    stalled = None
    bridge_status = status_path_for(str(tmp_path / 'live_bridge.log'))    # the run's
    try:
        url = wait_for(lambda: run.poll() is not None or read_status(bridge_status).get(
            'address'), 60.0, "the live bridge of run_experiment served")
        assert run.poll() is None, run.communicate()
        stalled = subprocess.Popen([node, os.path.join(CLIENT_DIR, 'live_client.mjs'), 'stall',
                                    url], stdout=subprocess.PIPE, text=True, cwd=CLIENT_DIR)
        started = stalled.stdout.readline()
        assert json.loads(started)['stalled'], 'the client subscribed nothing'
        errors = run.stderr.read()
        assert run.wait(timeout=300) == 0, errors
        output = run.stdout.read()
    finally:
        for proc in (stalled, run):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    assert '20000 states, 4000 commands recorded' in output
    final = read_status(bridge_status)
    assert final['final'] and final['counters']['relayed'] > 0, final


LAYOUT = os.path.join(ROOT, 'config', 'foxglove_layout.json')
PATH_RE = re.compile(r'^(/[\w/]+)\.([\w.\[\]]+)$')


def _message_paths(value):
    """Every string in the layout's panel configs that is a message path /topic.field..."""
    if isinstance(value, dict):
        for v in value.values():
            yield from _message_paths(v)
    elif isinstance(value, list):
        for v in value:
            yield from _message_paths(v)
    elif isinstance(value, str) and PATH_RE.match(value):
        yield value


def _field_exists(store, msgtype: str, fields: str) -> bool:
    """``fields`` (a.b[2].c) names a field of ``msgtype`` in its definition."""
    for part in fields.split('.'):
        name, _, index = part.partition('[')
        found = dict(store.fielddefs[msgtype][1]).get(name)
        if found is None:
            return False
        kind, detail = found
        if index:                                    # an array: look at its elements
            if kind.name not in ('ARRAY', 'SEQUENCE'):
                return False
            kind, detail = detail[0]
        msgtype = detail if kind.name == 'NAME' else None
        if msgtype is None and part != fields.split('.')[-1]:
            return False                             # a base type has no fields
    return True


def test_layout_plots_fields_that_exist_on_relayed_topics():
    with open(LAYOUT, encoding='utf-8') as f:
        layout = json.load(f)
    store = mcap_format.truss_typestore()
    (script,) = layout['userNodes'].values()
    script_inputs = json.loads(re.search(r'inputs = (\[.*?\]);', script['sourceCode']).group(1))
    script_output = re.search(r'output = "(.*?)";', script['sourceCode']).group(1)
    assert set(script_inputs) <= set(LIVE_CHANNEL_TYPES)
    paths = list(_message_paths(layout['configById']))
    assert len(paths) >= 15
    for path in paths:
        topic, fields = PATH_RE.match(path).groups()
        if topic == script_output:
            assert fields == 'x_d', path
            continue
        assert topic in LIVE_CHANNEL_TYPES, path
        assert _field_exists(store, LIVE_CHANNEL_TYPES[topic], fields), path
    shown = set(re.findall(r'"(\w+![\w]+)"', json.dumps(layout['layout'])))
    assert shown == set(layout['configById'])          # every panel placed, none missing
    assert {p.split('!')[0] for p in shown} >= {'Plot', 'DiagnosticSummary', 'Parameters'}
    titles = {c.get('foxglovePanelTitle') for c in layout['configById'].values()}
    assert {'x and x_d', 'u', 's and d_hat', 'rule activations psi_r'} <= titles
    phase = layout['configById']['Plot!phase_plane']
    assert (phase['xAxisVal'], phase['xAxisPath']['value'], phase['paths'][0]['value']) == \
        ('custom', f'{STATE}.x', f'{STATE}.x_dot')


def test_the_bridge_counters_reach_the_client_on_diagnostics(live_loop):
    """Check that /diagnostics, with the bridge's own counters, reaches the client.

    /diagnostics (plant, controller, bridge: one status each per second) is relayed, and
    the bridge's own status carries what it relayed and lost.
    """
    url, _, _ = live_loop
    code, result, stderr = live_client('stream', url, DIAGNOSTICS, '--seconds', '4',
                                       '--nominal-rate', '3', '--tolerance', '0.34',
                                       '--all', '1')
    assert code == 0, stderr
    statuses = {s['name']: s for m in result['messages'] for s in m['status']}
    assert {'/truss_plant', '/fuzzy_fl_controller', '/live_bridge'} <= set(statuses)
    bridge = {kv['key']: kv['value'] for kv in statuses['/live_bridge']['values']}
    assert {'relayed', 'lost_before_bridge', 'client_backlog', 'clients_subscribed',
            'client_connections', 'client_protocol_errors', 'handshakes_refused',
            'client_outbox_full_reports', 'client_outbox_drops_happened'} <= set(bridge)
    assert int(bridge['client_connections']) >= 1
    assert int(bridge['relayed']) > 0 and bridge['client_backlog'] == '1024'


def test_a_change_made_with_ros_reaches_a_client_watching_the_parameter(live_loop, ros_node):
    from rclpy.parameter import Parameter
    url, bridge, _ = live_loop
    watcher = subprocess.Popen([shutil.which('node'), os.path.join(CLIENT_DIR, 'live_client.mjs'),
                                'watch', url, '/fuzzy_fl_controller.lambda', '0.9'],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               cwd=CLIENT_DIR)
    try:
        wait_for_status(bridge, lambda status: '/fuzzy_fl_controller.lambda' in status.get(
            'watched', ()), 'had a client watch /fuzzy_fl_controller.lambda')
        change = [Parameter('lambda', value=0.9)]
        # each set publishes a parameter event; the first ones can go out before discovery
        # has matched the bridge's subscription with the controller's publisher
        deadline = time.monotonic() + 30.0
        while watcher.poll() is None and time.monotonic() < deadline:
            assert set_parameters(ros_node, 'fuzzy_fl_controller', change)[0].successful
            spin_until(ros_node, lambda: watcher.poll() is not None, 1.0)
        out, err = watcher.communicate(timeout=30)
    finally:
        if watcher.poll() is None:
            watcher.kill()
            watcher.wait()
    assert watcher.returncode == 0, err
    assert json.loads(out.splitlines()[-1])['update'] == [
        {'name': '/fuzzy_fl_controller.lambda', 'value': 0.9, 'type': 'float64'}]


def test_channels_come_and_go_with_their_publishers(node_processes):
    bridge = node_processes('truss_live', 'live_bridge', '-p', 'port:=0')
    url = live_address(bridge)
    code, alone, stderr = live_client('channels', url, '--until', DIAGNOSTICS)
    assert code == 0, stderr
    assert alone['channels'] == [DIAGNOSTICS]           # its own counters, nothing else
    plant = node_processes('truss_plant', 'plant_node', *REALTIME)
    code, with_plant, stderr = live_client('channels', url, '--until', STATE,
                                           '--until', CLOCK)
    assert code == 0, stderr
    assert with_plant['channels'] == sorted([CLOCK, DIAGNOSTICS, STATE])
    assert plant.stop() == 0
    # /clock goes after the state's channel (the bridge goes through its topics in order)
    code, after, stderr = live_client('channels', url, '--until-gone', CLOCK)
    assert code == 0, stderr
    assert after['channels'] == [DIAGNOSTICS]


def test_a_bridge_in_a_namespace_relays_the_truss_topics_of_that_namespace(node_processes,
                                                                          tmp_path):
    bridge = node_processes('truss_live', 'live_bridge', '-r', '__ns:=/rig_a', '-p', 'port:=0')
    url = live_address(bridge)
    rig_state = contract.STATE.resolve('/rig_a')
    assert bridge.status()['relaying'] == [t.resolve('/rig_a') for t in contract.TOPICS]
    assert bridge.status()['parameter_nodes'] == ['/rig_a/fuzzy_fl_controller']
    for ns, name in (('/rig_a', 'plant_rig_a'), ('/', 'plant_default_namespace')):
        node_processes('truss_plant', 'plant_node', *REALTIME, '-r', f'__ns:={ns}',
                       '-p', 'expected_subscribers:=0',          # steps without a controller
                       '-p', f"publish_clock:={'true' if ns == '/rig_a' else 'false'}",
                       name=name)
    code, channels, stderr = live_client('channels', url, '--until', rig_state,
                                         '--until', CLOCK)
    assert code == 0, stderr
    assert channels['channels'] == sorted([CLOCK, DIAGNOSTICS, rig_state])   # not /truss/state
    code, result, stderr = live_client('stream', url, rig_state, '--seconds', '1',
                                       '--nominal-rate', repr(nominal_state_rate()),
                                       '--tolerance', '0.5')
    assert code == 0, stderr
    assert result['received'] > 0 and set(result['first']) >= {'step', 'tau', 'x'}


def test_a_port_in_use_stops_the_bridge_with_the_address_named(node_processes):
    first = node_processes('truss_live', 'live_bridge', '-p', 'port:=0')
    port = live_address(first).rsplit(':', 1)[1]
    second = node_processes('truss_live', 'live_bridge', '-p', f'port:={port}',
                            name='second_bridge')
    second.expected_exit_code = 2
    deadline = time.monotonic() + 30
    while second.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert second.poll() == 2, second.log_tail()
    assert f'cannot serve on 127.0.0.1:{port}' in second.log_tail()
