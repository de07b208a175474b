"""truss_device: its options and parameter file, and its command timeout at each step's time.

The schedule is driven by hand: no waiting, no timing.
"""

import math
import os
import socket

import pytest

from truss_plant.core.model import PlantConfig
from truss_plant.hardware import protocol
from truss_plant.hardware.device import TrussDevice
from truss_plant.tools.truss_device import build_parser, configure, main

PAPER_YAML = os.path.join(os.path.dirname(__file__), '..', '..', '..', 'config', 'paper.yaml')


def test_parameters_come_from_the_file_then_the_options():
    config, seconds_per_tau = configure(build_parser().parse_args(
        ['--params-file', PAPER_YAML, '--gamma', '0.03', '--initial-state', '0.5', '0.1',
         '--seconds-per-tau', '0.5']))
    paper = PlantConfig.from_dict({'alpha2': 124.0, 'alpha3': 1.45e4, 'gamma': 0.03,
                                   'initial_state': [0.5, 0.1]})
    assert config == paper and seconds_per_tau == 0.5
    config, seconds_per_tau = configure(build_parser().parse_args(['--params-file',
                                                                   PAPER_YAML]))
    assert config.truss.gamma == 0.02 and seconds_per_tau == 1.0
    assert config.step_size == math.pi / 500


@pytest.mark.parametrize('args, message', [
    (['--gamma', '-1'], "parameter 'gamma' = -1.0 is invalid: a finite double, >= 0"),
    (['--params-file', '/nonexistent.yaml'], 'cannot read parameter file /nonexistent.yaml'),
    (['--command-timeout', '0'], '--command-timeout 0.0 must be positive'),
    (['--command-limit', 'inf'], '--command-limit inf must be positive'),
    (['--plant-rate-factor', 'nan'], "parameter 'plant_rate_factor' = nan is invalid"),
    (['--peer-timeout', '0'], '--peer-timeout 0.0 must be positive'),
    (['--peer', 'driver'], "--peer 'driver' is not 'host:port'"),
    (['--key-file', '/nonexistent.key'], 'key file /nonexistent.key: cannot read it'),
    (['--bind', '0.0.0.0'], '--bind 0.0.0.0 is not a loopback address and the link has no key'),
])
def test_bad_options_exit_2_naming_the_problem(capsys, args, message):
    assert main(args + ['--port', '0']) == 2
    assert message in capsys.readouterr().err


def test_a_port_in_use_exits_2_naming_it(capsys):
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(('127.0.0.1', 0))
    port = taken.getsockname()[1]
    assert main(['--port', str(port)]) == 2
    assert f'cannot bind 127.0.0.1:{port}: Address already in use' in capsys.readouterr().err
    taken.close()


def test_a_command_is_held_only_while_fresh_at_each_steps_own_time():
    """A command older than the timeout at a step's scheduled time is not applied.

    Also when the device catches up steps after a stall: zero force, flagged, said once.
    """
    log = []
    device = TrussDevice(PlantConfig.from_dict({}), 0.01 / (math.pi / 500),    # 10 ms steps
                         ('127.0.0.1', 0), command_timeout=0.1, log=log.append)
    driver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    driver.bind(('127.0.0.1', 0))
    driver.settimeout(5.0)
    driver.sendto(protocol.encode_actuator(7, 0, 0, 0.25), device.address)
    driver.sendto(b'TRUS-not-a-packet', device.address)
    driver.sendto(protocol.encode_actuator(7, 0, 0, 0.5), device.address)   # repeated: old
    driver.sendto(protocol.encode_actuator(7, 1, 0, 1e300), device.address)  # too large
    while device.counters['commands'] + device.counters['malformed'] < 2 or \
            device.counters['commands_out_of_order'] + device.counters['commands_invalid'] < 2:
        device.receive()
    arrival = device.command_arrival_ns
    device.started_ns = device.next_ns = arrival - 2 * device.period_ns
    for _ in range(40):                  # t_0 .. t_39: catching up, as after a stall
        device.tick()
    samples = [protocol.decode(driver.recv(2048)) for _ in range(40)]
    assert [p.sequence for p in samples] == list(range(40))
    for p in samples[1:]:
        step_start = device.started_ns + (p.sequence - 1) * device.period_ns
        fresh = step_start - arrival <= 0.1e9
        assert p.payload.force == (0.25 if fresh else 0.0), p.sequence
        assert p.payload.command_stale == (not fresh)
    forces = [p.payload.force for p in samples[1:]]
    assert forces == [0.25] * 13 + [0.0] * 26      # steps from t_0 to t_12 = arrival + 0.1 s
    assert device.counters['command_lapses'] == 1
    assert device.counters['malformed'] == 1 and device.counters['commands_out_of_order'] == 1
    assert device.counters['commands_invalid'] == 1
    assert sum('zero force until commands return' in line for line in log) == 1
    assert any('ignored a malformed packet' in line for line in log)
    device.close()
    driver.close()


def test_the_device_reads_a_parameter_file_with_the_rules_of_the_nodes(tmp_path):
    """Check that ``1.45e4`` is a float for the device as for a node, node entries win."""
    from truss_plant.tools.truss_device import load_params_file
    path = tmp_path / 'p.yaml'
    path.write_text('/**:\n  ros__parameters: {omega: 5e-1, gamma: 1.0}\n'
                    'truss_plant:\n  ros__parameters: {alpha3: 1.45e4, gamma: 2e-2}\n'
                    'fuzzy_fl_controller:\n  ros__parameters: {mode: fl}\n')
    assert load_params_file(str(path)) == {'omega': 0.5, 'alpha3': 14500.0, 'gamma': 0.02}
    with pytest.raises(ValueError, match='cannot read parameter file'):
        load_params_file(str(tmp_path / 'missing.yaml'))
