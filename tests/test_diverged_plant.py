"""A plant whose state diverges takes its fault path; run_experiment fails naming it and tau."""

import json

import numpy as np

from conftest import PAPER_YAML, spin_until, start_experiment
from fuzzy_fl_controller.core.closed_loop import simulate
from truss_plant.core.divergence import within_bound
from truss_runtime.status import read_status
from truss_studies.scenario import load_scenario

# x(0) = 2.2 is beyond what RK4 at h = pi/500 holds: the state leaves the divergence bound at
# step 11, in the third control interval of the paper's fuzzy controller; the controller's
# state_bounds as wide as the divergence bound, so that it answers every state with the law,
# as the offline core does (by default it answers |x| > 1.5 with the safe command)
OVERRIDES = ['truss_plant.initial_state=[2.2, 0.0]',
             'fuzzy_fl_controller.state_bounds=[-100.0, 100.0, -10000.0, 10000.0]']


def test_a_diverged_plant_takes_its_fault_path_and_the_run_names_it_and_tau(ros_node,
                                                                           tmp_path):
    """Check the lockstep run of a plant that diverges at step 11 against the offline core.

    The plant never publishes the diverged state: /diagnostics ERROR naming the step and the
    state, its status file says where (``diverged``), it exits with code 1, and
    run_experiment fails naming the plant and tau; trajectory.csv holds the 11 states
    before, bit for bit those of scripts/simulate, and metrics.json marks the run diverged
    at the same tau.
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    errors = []

    def on_diagnostics(msg):
        errors.extend(s.message for s in msg.status
                      if s.name == '/truss_plant' and s.level == DiagnosticStatus.ERROR)
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    proc = start_experiment(tmp_path, mode='lockstep', periods=1, overrides=OVERRIDES)
    try:
        assert spin_until(ros_node, lambda: proc.poll() is not None, 120.0), 'no end'
    finally:
        if proc.poll() is None:
            proc.kill()
        _, stderr = proc.communicate()
    plant, controller, _ = load_scenario(PAPER_YAML, OVERRIDES)
    ref = simulate(plant, controller, 1)
    assert len(ref.x) == 11 and ref.diverged_tau == 11 * plant.step_size
    assert proc.returncode == 1, stderr
    assert ('run_experiment: FAILED: truss_plant exited with code 1: ' in stderr
            and f'the truss diverged at step 11, tau = {ref.diverged_tau:.9g}: x = ' in stderr), \
        stderr
    assert errors and 'diverged at step 11' in errors[0] and 'x_dot = ' in errors[0], errors
    status = read_status(str(tmp_path / 'truss_plant.status.json'))
    where = status['diverged']
    assert (where['step'], where['tau']) == (11, ref.diverged_tau), where
    assert not within_bound(where['x'], where['x_dot']), where
    assert status['exit_code'] == 1 and 'diverged at step 11' in status['fault'], status
    assert status['counters']['published'] == 11, status['counters']
    ros = np.loadtxt(tmp_path / 'trajectory.csv', delimiter=',', skiprows=1)
    assert ros.tolist() == np.column_stack([ref.tau, ref.x, ref.x_dot, ref.force]).tolist()
    metrics = json.loads((tmp_path / 'metrics.json').read_text())
    assert metrics['diverged'] is True and metrics['diverged_tau'] == ref.diverged_tau
    assert metrics['max_abs_error'] == float('inf')
