"""The driver template (driver_node) with its simulated hardware adapter, over ROS."""

import json

import numpy as np
from test_check_plant import check_plant, verdicts

from conftest import PAPER_YAML, run_experiment
from truss_runtime.processes import status_path_for
from truss_runtime.status import read_status
from truss_studies.run_log import read_run

NOISY = ['truss_plant.sensor_noise=[0.001, 0.002]', 'truss_plant.noise_seed=3',
         'truss_plant.sensor_resolution=[0.0001, 0.0]']


def _run(tmp_path, name, **options):
    out = tmp_path / name
    result = run_experiment(out, mode='lockstep', periods=6, wait=300, **options)
    assert result.returncode == 0, result.stderr
    return out


def test_controller_runs_unchanged_against_the_driver_with_noisy_sensing(tmp_path):
    ideal = read_run(str(_run(tmp_path, 'ideal') / 'run.mcap')).trajectory()
    out = _run(tmp_path, 'noisy', plant='driver_node', overrides=NOISY)
    noisy = read_run(str(out / 'run.mcap')).trajectory()
    assert len(noisy.x) == len(ideal.x) == 12000          # every step, no message lost
    dx = noisy.x - ideal.x
    assert 5e-4 < np.std(dx[:200]) < 2e-3                 # the sensor noise is there
    assert np.allclose(noisy.x / 1e-4, np.round(noisy.x / 1e-4), atol=1e-6)   # quantized
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['max_abs_error'] < 0.02 and metrics['snap_through_count'] == 0
    plant = read_status(status_path_for(str(out / 'truss_plant.log')))
    assert plant['final'] and plant['counters']['timeouts'] == 0, plant


def test_driver_with_sensor_imperfections_passes_the_conformance_check(
        node_processes, tmp_path):
    node_processes('truss_plant', 'driver_node', '--params-file', PAPER_YAML,
                   '-p', 'expected_subscribers:=1', '-p', 'sensor_noise:=[0.001, 0.002]',
                   '-p', 'sensor_delay_steps:=3')
    code, report, out = check_plant(tmp_path, '--duration', '2')
    assert code == 0 and all(verdicts(report).values()), out


def test_a_lagging_actuator_fails_the_command_response_clause(node_processes, tmp_path):
    """The applied force reported by the driver is the lagged one, not the command."""
    node_processes('truss_plant', 'driver_node', '--params-file', PAPER_YAML,
                   '-p', 'expected_subscribers:=1', '-p', 'actuator_time_constant:=0.05')
    code, report, out = check_plant(tmp_path, '--duration', '2')
    assert code == 1, out
    failed = [name for name, ok in verdicts(report).items() if not ok]
    assert failed == ['command response'], out
