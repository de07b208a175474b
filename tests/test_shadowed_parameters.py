"""A real plant_node warns about the ``-p`` values that its parameter file overrules.

By ROS 2's precedence the node's own entry of ``config/paper.yaml`` (``truss_plant:``) wins
over ``-p``; a ``-p`` for what the file sets under ``/**`` only, or does not set, applies.
"""

import os
import re
import subprocess

from truss_runtime.processes import find_executable

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER_YAML = os.path.join(ROOT, 'config', 'paper.yaml')


def run_plant(*ros_args, timeout=60):
    """Run plant_node alone, realtime, for a few steps; (exit code, output)."""
    command = [find_executable('truss_plant', 'plant_node'), '--ros-args',
               '--params-file', PAPER_YAML, *ros_args,
               '-p', 'time_mode:=realtime', '-p', 'periods:=0.02',
               '-p', 'shutdown_when_done:=true',
               '-p', 'expected_subscribers:=0', '-p', 'ack_timeout:=0.0',
               '-p', 'thread_priority:=0']
    done = subprocess.run(command, capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)
    return done.returncode, done.stdout + done.stderr


def warnings_of(output):
    return re.findall(r'\[WARN\] \[[\d.]+\] \[truss_plant\]: (-p .*)', output)


def test_the_plant_names_the_p_value_its_file_overrules():
    code, output = run_plant('-p', 'gamma:=0.03', '-p', 'seconds_per_tau:=0.5')
    assert code == 0, output
    assert warnings_of(output) == [
        f"-p gamma:=0.03 is ignored: {PAPER_YAML} sets gamma for 'truss_plant', which wins "
        'over -p; the node uses gamma = 0.02. To override it, give a second --params-file '
        f'after {PAPER_YAML} (or, to the scripts, --set truss_plant.gamma=...)']


def test_a_second_parameter_file_overrides_without_a_warning(tmp_path):
    second = tmp_path / 'gamma.yaml'
    second.write_text('truss_plant:\n  ros__parameters: {gamma: 0.03}\n', encoding='utf-8')
    status = tmp_path / 'status.json'
    code, output = run_plant('--params-file', str(second), '-p', f'status_file:={status}')
    assert code == 0, output
    assert warnings_of(output) == []
    assert status.is_file()              # -p applied: the file sets no status_file
