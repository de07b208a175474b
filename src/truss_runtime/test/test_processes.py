"""The process supervisor: commands, status files, stopping."""

import os
import signal
import sys
import time

from truss_runtime.processes import NodeProcess, status_path_for

# a process that takes its status file from ``-p status_file:=PATH`` as a node does, reports
# itself active, and on SIGINT (unless told to ignore it) reports its counters and ends
CHILD = '''
import signal, sys, time
from truss_runtime.status import StatusFile
path = sys.argv[sys.argv.index('-p') + 1].split(':=', 1)[1]
status = StatusFile(path, 'child')
stop = []
ignore = 'ignore-sigint' in sys.argv
signal.signal(signal.SIGINT, signal.SIG_IGN if ignore else lambda *a: stop.append(1))
status.update(lifecycle_state='active')
print('a line for people', flush=True)
while not stop:
    time.sleep(0.01)
status.update(counters={'ticks': 3}, final=True)
'''


def _wait_for(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, 'timed out'
        time.sleep(0.02)


def test_a_command_gets_its_status_file_and_reports_through_it(tmp_path):
    log = str(tmp_path / 'child.log')
    status = status_path_for(log)
    assert status == str(tmp_path / 'child.status.json')
    with open(status, 'w', encoding='utf-8') as f:
        f.write('{"final": true, "left": "by an earlier process"}')
    proc = NodeProcess.from_command('child', [sys.executable, '-c', CHILD], log, status)
    assert proc.command[-3:] == ['--ros-args', '-p', f'status_file:={status}']
    proc.start()
    assert proc.status().get('left') is None          # the earlier process's file is gone
    _wait_for(lambda: proc.status().get('lifecycle_state') == 'active')
    assert proc.poll() is None and proc.status()['pid'] == proc.process.pid
    assert proc.stop() == 0
    assert proc.status()['final'] and proc.status()['counters'] == {'ticks': 3}
    assert 'a line for people' in proc.log_tail()


def test_stop_escalates_to_sigterm_for_a_process_that_ignores_sigint(tmp_path):
    log = str(tmp_path / 'stubborn.log')
    with NodeProcess.from_command('stubborn', [sys.executable, '-c', CHILD, 'ignore-sigint'],
                                  log, status_path_for(log)) as proc:
        proc.start()
        _wait_for(lambda: proc.status().get('lifecycle_state') == 'active')
        assert proc.stop(timeout=0.5) == -signal.SIGTERM
        assert not proc.status().get('final')
    assert proc.wait(0.0)                     # ended; leaving the block stops nothing more


def test_an_installed_node_takes_its_status_file_after_its_ros_arguments(tmp_path):
    proc = NodeProcess('plant', 'truss_plant', 'plant_node', ['-p', 'periods:=1.0'],
                       str(tmp_path / 'plant.log'), str(tmp_path / 'plant.status.json'))
    assert os.path.basename(proc.command[0]) == 'plant_node'
    assert proc.command[1:] == ['--ros-args', '-p', 'periods:=1.0', '-p',
                                f"status_file:={tmp_path / 'plant.status.json'}"]
    without = NodeProcess('plant', 'truss_plant', 'plant_node', [], str(tmp_path / 'p.log'))
    assert without.command[1:] == ['--ros-args'] and without.status() == {}
