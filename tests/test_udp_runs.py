"""run_experiment with driver_node over UDP: its report when the device dies or is absent."""

import os
import signal
import socket

from udp_device import kill9, lifecycle_state

from conftest import run_experiment, start_experiment, wait_for


def test_run_experiment_fails_naming_the_driver_and_why_when_its_device_dies(
        truss_device, ros_node, tmp_path):
    """Check that run_experiment names the driver and why when its device dies.

    run_experiment --plant driver_node with adapter:=udp (realtime, its own processes)
    against a truss_device that is killed (-9) mid-run: the driver's read times out, it
    takes its fault path and exits with code 1 at once (shutdown_when_done), and
    run_experiment exits 1 with 'FAILED: truss_plant exited with code 1: <the reason>' on
    stderr; the controller and the recorder stop cleanly (no other failure is reported).
    """
    device = truss_device('truss_device', 1.0)
    out = tmp_path / 'run'
    run = start_experiment(
        out, mode='realtime', periods=1000, timeout=240, plant='driver_node',
        overrides=["truss_plant.adapter='udp'",
                   f"truss_plant.device_address='{device.address}'"],
        start_new_session=True)
    try:
        # mid-run: the driver connected to the device and stepping, the controller active
        device.driver(60.0)
        for name in ('truss_plant', 'fuzzy_fl_controller'):
            wait_for(lambda: run.poll() is not None
                     or lifecycle_state(ros_node, name) == 'active',
                     60.0, f'{name} of run_experiment activated')
        assert run.poll() is None, run.communicate()
        kill9(device.proc)
        stdout, stderr = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.wait()
    assert run.returncode == 1, f'exit {run.returncode}\n{stdout}\n{stderr}'
    failures = [line for line in stderr.splitlines() if 'FAILED: ' in line]
    assert len(failures) == 1, stderr
    assert failures[0].startswith(
        'run_experiment: FAILED: truss_plant exited with code 1: stepping thread died: '
        f'AdapterError: no sample from the device at {device.address} for '), failures[0]
    assert f'--- last lines of {out}/truss_plant.log' in stderr
    assert (out / 'run.mcap').exists(), 'no recording of the failed run'


def test_run_experiment_fails_naming_the_driver_and_why_without_a_device(tmp_path):
    """Check that run_experiment names the driver and why when there is no device.

    run_experiment --plant driver_node with adapter:=udp and no device at the address:
    the driver's configure fails (no sample within device_connect_timeout), it exits with
    code 2, and run_experiment exits 1 naming truss_plant and the reason.
    """
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)    # a port nobody answers on
    silent.bind(('127.0.0.1', 0))
    address = '127.0.0.1:%d' % silent.getsockname()[1]
    try:
        run = run_experiment(
            tmp_path / 'run', mode='realtime', periods=100, timeout=120, plant='driver_node',
            overrides=["truss_plant.adapter='udp'",
                       f"truss_plant.device_address='{address}'",
                       'truss_plant.device_connect_timeout=0.3'], wait=180)
    finally:
        silent.close()
    assert run.returncode == 1, f'exit {run.returncode}\n{run.stdout}\n{run.stderr}'
    failures = [line for line in run.stderr.splitlines() if 'FAILED: ' in line]
    assert failures == [
        'run_experiment: FAILED: truss_plant exited with code 2: configure: AdapterError: no '
        f'sample from the device at {address} within 0.3 s (is truss_device running there?)'
    ], run.stderr
