"""A plant whose state diverges takes its fault path; the run's report and metrics say where."""

import json
import shutil
import time

from conftest import PAPER_YAML, ROOT, spin_until
from fuzzy_fl_controller.core.closed_loop import simulate
from truss_plant.core.divergence import within_bound
from truss_studies.scenario import load_scenario

# x(0) = 2.2 is beyond what RK4 at h = pi/500 holds: the state leaves the divergence bound at
# step 11, in the third control interval of the paper's fuzzy controller; the controller's
# state_bounds as wide as the divergence bound, so that it answers every state with the law,
# as the offline core does (by default it answers |x| > 1.5 with the safe command)
OVERRIDES = ['truss_plant.initial_state=[2.2, 0.0]',
             'fuzzy_fl_controller.state_bounds=[-100.0, 100.0, -10000.0, 10000.0]']


def test_a_diverged_plant_takes_its_fault_path_naming_the_step_and_state(ros_node,
                                                                        node_processes,
                                                                        tmp_path):
    """Check the lockstep plant that diverges at step 11 against the offline core.

    The plant publishes the 11 states before, bit for bit those of closed_loop.simulate,
    never the diverged one; /diagnostics ERROR names the step and the state; its status file
    says where (``diverged``) and why (``fault``); it exits with code 1, which run_experiment
    reports as ``truss_plant exited with code 1: <the reason, with step and tau>``.
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from truss_bringup.experiment import exit_report
    from truss_msgs.msg import TrussState
    from truss_runtime.contract import LOOP_QOS, STATE
    from truss_runtime.param_files import apply_overrides, load_parameter_file, to_parameter_yaml
    params = tmp_path / 'diverging.yaml'           # as --set writes it: the file wins over -p
    params.write_text(to_parameter_yaml(apply_overrides(load_parameter_file(PAPER_YAML),
                                                        OVERRIDES)))
    errors, states = [], {}

    def on_diagnostics(msg):
        errors.extend(s.message for s in msg.status
                      if s.name == '/truss_plant' and s.level == DiagnosticStatus.ERROR)
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    ros_node.create_subscription(TrussState, STATE.name,      # the first request may come
                                 lambda m: states.setdefault(m.step, m), LOOP_QOS)  # twice
    args = ('--params-file', str(params), '-p', 'time_mode:=lockstep')
    node_processes('fuzzy_fl_controller', 'controller_node', *args)
    plant = node_processes('truss_plant', 'plant_node', *args, '-p', 'periods:=1.0',
                           '-p', 'shutdown_when_done:=true',
                           '-p', 'expected_subscribers:=2',     # the controller and us
                           name='truss_plant')
    plant.expected_exit_code = 1
    assert spin_until(ros_node, lambda: plant.poll() is not None, 120.0), plant.log_tail()
    assert spin_until(ros_node, lambda: errors and len(states) >= 11, 5.0), (errors, states)
    scenario, controller, _ = load_scenario(str(params), [])
    ref = simulate(scenario, controller, 1)
    assert len(ref.x) == 11 and ref.diverged_tau == 11 * scenario.step_size
    assert sorted(states) == list(range(11)), sorted(states)
    assert [(m.tau, m.x, m.x_dot, m.force) for m in map(states.get, range(11))] == \
        list(zip(ref.tau, ref.x, ref.x_dot, ref.force))
    reason = f'the truss diverged at step 11, tau = {ref.diverged_tau:.9g}: x = '
    assert reason in errors[0] and 'x_dot = ' in errors[0], errors
    status = plant.status()
    where = status['diverged']
    assert (where['step'], where['tau']) == (11, ref.diverged_tau), where
    assert not within_bound(where['x'], where['x_dot']), where
    assert plant.poll() == 1 and status['exit_code'] == 1, status
    report = exit_report(plant.name, plant.poll(), status)
    assert report.startswith('truss_plant exited with code 1: ') and reason in report, report


def test_run_experiment_marks_the_metrics_of_a_run_whose_plant_diverged(tmp_path, capsys):
    """metrics.json of a run whose plant diverged: diverged, the plant's tau, inf error."""
    from truss_bringup.experiment import describe
    from truss_bringup.run_experiment import _outputs
    from truss_runtime.status import StatusFile
    exp = describe(str(tmp_path), PAPER_YAML, [], 'lockstep', 1.0, 'plant_node', None, '/')
    shutil.copy(f'{ROOT}/tests/data/paper_1period.mcap', exp.recording)   # 2000 states
    tau = 2000 * exp.plant.step_size
    StatusFile(exp.process(exp.final_process).status_file, '/truss_plant').update(
        diverged={'step': 2000, 'tau': tau, 'x': float('nan'), 'x_dot': 0.0})
    assert _outputs(exp, ['truss_plant exited with code 1'], time.monotonic()) == []
    metrics = json.loads((tmp_path / 'metrics.json').read_text())
    assert metrics['diverged'] is True and metrics['diverged_tau'] == tau, metrics
    assert metrics['max_abs_error'] == float('inf') and metrics['snap_through_count'] == 0
    assert '2000 states' in capsys.readouterr().out
