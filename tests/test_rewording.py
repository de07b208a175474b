"""THE REWORDING TEST: every log message of the nodes blanked, and everything still works.

What one process learns from another travels as data (status files, topics, services,
/diagnostics), never as a parsed log line; logs are for people and may be reworded freely.
Here every child process runs with tests/rewording/sitecustomize.py on its PYTHONPATH
(tests/blanked_logs.py), which replaces the text of every message the nodes log (through
rclpy, and truss_device's prints) with the placeholder ``LOG``, without touching production
code. Under it:

* run_experiment in realtime ends with its recording; in lockstep, with its progress
  display, it runs test_experiment.py's namespaced run;
* a run whose controller faults fails naming the controller and the reason of its fault;
* the bench's ROS sections (lockstep with its replica, realtime, soak) report their figures
  (test_bench.py runs its smoke run this way);
* the suite's helpers (node_processes, the device and live-view helpers) still learn what
  they wait for.

Each test also checks that the logs really were blanked, so that it cannot pass by reading
them.
"""

from pathlib import Path

from blanked_logs import PLACEHOLDER, assert_blanked

from conftest import PAPER_YAML, run_experiment, wait_for


def test_a_realtime_run_ends_with_its_recording(blanked, tmp_path):
    from truss_studies.run_log import read_run
    result = run_experiment(tmp_path, mode='realtime', periods=1, wait=300,
                            overrides=['/**.seconds_per_tau=0.2'])
    assert result.returncode == 0, result.stderr
    states, commands = read_run(str(tmp_path / 'run.mcap')).steps_recorded()
    assert states > 1000 and commands > 100, (states, commands)
    for name in ('truss_plant', 'fuzzy_fl_controller'):
        assert_blanked(tmp_path / f'{name}.log')


def test_a_run_whose_controller_faults_fails_naming_it_and_the_reason(blanked, tmp_path,
                                                                     monkeypatch):
    """Report a controller fault with its reason, which only the status file holds.

    The controller's control law raises at its 61st step (tests/failing_controller.py); its
    log says LOG, so the reason in the runner's report can only come from its status file.
    """
    monkeypatch.setenv('TRUSS_REWORDING_FAIL_CONTROL_AFTER', '60')
    result = run_experiment(tmp_path, mode='realtime', periods=1, wait=300,
                            overrides=['/**.seconds_per_tau=0.2'])
    assert result.returncode == 1, result.stderr
    failures = [line for line in result.stderr.splitlines() if 'FAILED: ' in line]
    assert len(failures) == 1, result.stderr
    assert failures[0].startswith(
        'run_experiment: FAILED: fuzzy_fl_controller exited with code 1: '), failures[0]
    assert 'ZeroDivisionError: control law: division by zero' in failures[0], failures[0]
    assert_blanked(tmp_path / 'fuzzy_fl_controller.log')
    assert (tmp_path / 'run.mcap').exists(), 'no recording of the failed run'


def test_the_test_helpers_learn_what_they_wait_for(blanked, node_processes, tmp_path):
    """Learn from status files what the helpers wait for, with blanked logs.

    node_processes' status files, the live bridge's address and truss_device's address.
    """
    from test_live_bridge import live_address
    from udp_device import Device
    bridge = node_processes('truss_live', 'live_bridge', '-p', 'port:=0')
    assert live_address(bridge).startswith('ws://127.0.0.1:')
    node_processes('fuzzy_fl_controller', 'controller_node', '--params-file', PAPER_YAML,
                   '-p', 'expected_subscribers:=1')
    plant = node_processes('truss_plant', 'plant_node', '--params-file', PAPER_YAML,
                           '-p', 'periods:=1.0', '-p', 'shutdown_when_done:=true',
                           '-p', 'expected_subscribers:=1')
    wait_for(lambda: plant.poll() is not None, 60.0, 'the plant ended its run')
    assert plant.poll() == 0, plant.log_tail()
    status = plant.status()
    assert status['run_complete']['steps'] == 1999 and status['acknowledged'] is True, status
    assert status['progress']['tau'] == status['progress']['tau_end'], status
    for proc in (plant, bridge):
        assert_blanked(proc.log_path)
    device = Device(tmp_path, 'truss_device', 1.0)
    try:
        assert device.address.startswith('127.0.0.1:')
        assert device.status()['session'] > 0
    finally:
        assert device.proc.stop() == 0
    assert device.status()['final']
    printed = Path(device.proc.log_path).read_text().split()
    assert printed and set(printed) == {PLACEHOLDER}, printed
