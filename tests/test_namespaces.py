"""Relative topic names: `-r __ns:=/rig_a` moves a plant-controller pair, and a recorder.

Two lockstep pairs on one graph, each equal to simulate for its own parameters, recorded by
one recorder. A recorder in a namespace is tested in test_recorder.py (a recording made by
hand).
"""

import time

import numpy as np
import pytest

from conftest import PAPER_YAML
from fuzzy_fl_controller.core.closed_loop import simulate
from truss_plant.core.model import decimation
from truss_studies.scenario import load_scenario

PERIODS = 1
RIGS = {'/rig_a': ["fuzzy_fl_controller.mode='fl'"],
        '/rig_b': ["fuzzy_fl_controller.mode='fuzzy'", 'fuzzy_fl_controller.lambda=0.6']}


def _ros_overrides(overrides):
    """'-p name:=value' arguments of 'node.name=value' overrides (all for the controller)."""
    args = []
    for item in overrides:
        name, value = item.split('.', 1)[1].split('=', 1)
        args += ['-p', f'{name}:={value.strip(chr(39))}']
    return args


def test_two_namespaced_lockstep_pairs_each_reproduce_simulate(node_processes, tmp_path,
                                                               capsys):
    out = tmp_path / 'rigs.mcap'
    topics = [f'{ns}/truss/{t}' for ns in RIGS
              for t in ('state', 'force_command', 'controller_status')] + ['/clock']
    recorder = node_processes('truss_recording', 'recorder_node', '-p', f'output:={out}',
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

    from truss_studies.run_log import NamespaceNotFound, read_run
    from truss_studies.tools import analyze, recheck
    with pytest.raises(NamespaceNotFound, match="no truss topics in namespace '/'.*"
                       "namespaces recorded: '/rig_a', '/rig_b'"):
        read_run(str(out))                      # the default namespace has no pair here
    x = {}
    for ns, overrides in RIGS.items():
        plant, controller, _ = load_scenario(PAPER_YAML, overrides)
        ref = simulate(plant, controller, PERIODS)
        log = read_run(str(out), ns)
        assert log.namespace == ns
        n_dec = decimation(plant.plant_rate_factor, controller.config.control_rate_factor)
        assert log.steps_recorded() == (len(ref.x), len(ref.x) // n_dec), f'{ns}: steps missing'
        traj = log.trajectory()
        x[ns] = traj.x
        assert np.max(np.abs(traj.x - ref.x)) <= 1e-9, ns
        assert np.max(np.abs(traj.x_dot - ref.x_dot)) <= 1e-9, ns
        assert np.max(np.abs(traj.force - ref.force)) <= 1e-9, ns
        assert np.array_equal(traj.tau, ref.tau), ns
        # the tools read the pair too: recheck reproduces its commands, analyze its metrics
        sets = [arg for item in overrides for arg in ('--set', item)]
        assert recheck.main([str(out), '--namespace', ns, '--params', PAPER_YAML,
                             *sets]) == 0, ns
        report = tmp_path / ns.strip('/')
        assert analyze.main([str(out), '--namespace', ns, '--params', PAPER_YAML,
                             '--out', str(report)]) == 0, ns
    assert np.max(np.abs(x['/rig_a'] - x['/rig_b'])) > 1e-3, 'the two rigs ran the same parameters'
    capsys.readouterr()
    assert recheck.main([str(out), '--namespace', '/rig_c', '--params', PAPER_YAML]) == 2
    assert "namespaces recorded: '/rig_a', '/rig_b'" in capsys.readouterr().err
