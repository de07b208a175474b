"""Relative topic names (issue 10, section 5): `-r __ns:=/rig_a` moves a plant-controller
pair; two lockstep pairs on one graph, each equal to simulate for its own parameters, recorded
by one recorder."""

import time

import numpy as np

from conftest import PAPER_YAML
from fuzzy_fl_controller.closed_loop import simulate
from fuzzy_fl_controller.scenario import load_scenario

PERIODS = 2
RIGS = {'/rig_a': ["fuzzy_fl_controller.mode='fl'"],
        '/rig_b': ["fuzzy_fl_controller.mode='fuzzy'", 'fuzzy_fl_controller.lambda=0.6']}


def _ros_overrides(overrides):
    """'-p name:=value' arguments of 'node.name=value' overrides (all for the controller)."""
    args = []
    for item in overrides:
        name, value = item.split('.', 1)[1].split('=', 1)
        args += ['-p', f'{name}:={value.strip(chr(39))}']
    return args


def _read_states(path):
    """{topic: {step: TrussState}} of every TrussState channel of the MCAP file."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    from truss_msgs.msg import TrussState
    found = {}
    with open(path, 'rb') as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if schema.name == 'truss_msgs/msg/TrussState':
                msg = deserialize_message(message.data, TrussState)
                found.setdefault(channel.topic, {})[msg.step] = msg
    return found


def test_two_namespaced_lockstep_pairs_each_reproduce_simulate(node_processes, tmp_path):
    out = tmp_path / 'rigs.mcap'
    topics = [f'{ns}/truss/{t}' for ns in RIGS
              for t in ('state', 'force_command', 'controller_status')] + ['/clock']
    recorder = node_processes('fuzzy_fl_controller', 'recorder_node', '-p', f'output:={out}',
                              '-p', 'topics:=[' + ','.join(f"'{t}'" for t in topics) + ']')
    plants = []
    for ns, overrides in RIGS.items():
        rig = ns.strip('/')
        node_processes('fuzzy_fl_controller', 'controller_node', '--params-file', PAPER_YAML,
                       '-r', f'__ns:={ns}', '-p', 'expected_subscribers:=2',
                       *_ros_overrides(overrides), name=f'controller_{rig}')
        plants.append(node_processes(
            'truss_plant', 'plant_node', '--params-file', PAPER_YAML, '-r', f'__ns:={ns}',
            '-p', f'periods:={PERIODS}.0', '-p', 'shutdown_when_done:=true',
            '-p', 'expected_subscribers:=2',
            '-p', f"publish_clock:={'true' if rig == 'rig_a' else 'false'}",  # one /clock
            name=f'plant_{rig}'))
    deadline = time.monotonic() + 300
    while any(p.poll() is None for p in plants):
        assert time.monotonic() < deadline, [p.log_tail() for p in plants]
        time.sleep(0.1)
    assert [p.poll() for p in plants] == [0, 0], [p.log_tail() for p in plants]
    assert recorder.stop() == 0, recorder.log_tail()

    recorded = _read_states(out)
    assert sorted(recorded) == [f'{ns}/truss/state' for ns in RIGS]
    for ns, overrides in RIGS.items():
        plant, controller, _ = load_scenario(PAPER_YAML, overrides)
        ref = simulate(plant, controller, PERIODS)
        states = recorded[f'{ns}/truss/state']
        assert sorted(states) == list(range(len(ref.x))), f'{ns}: states missing'
        x = np.array([states[k].x for k in sorted(states)])
        x_dot = np.array([states[k].x_dot for k in sorted(states)])
        force = np.array([states[k].force for k in sorted(states)])
        assert np.max(np.abs(x - ref.x)) <= 1e-9, ns
        assert np.max(np.abs(x_dot - ref.x_dot)) <= 1e-9, ns
        assert np.max(np.abs(force - ref.force)) <= 1e-9, ns
    a, b = (np.array([s.x for _, s in sorted(recorded[f'{ns}/truss/state'].items())])
            for ns in RIGS)
    assert np.max(np.abs(a - b)) > 1e-3, 'the two rigs ran the same parameters'
