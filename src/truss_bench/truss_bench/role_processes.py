"""The bench's child processes (:mod:`truss_bench.roles`), seen from the bench.

Each role runs as ``python -m truss_bench.roles ROLE`` under the project's one supervisor
(:class:`truss_runtime.processes.NodeProcess`), its output in a log file and its counters in
its status file, which the bench reads once the process has ended.

* :func:`start_echo`: the echo process of section 1.
* :func:`measure_lockstep_replica` (section 2's floor, run before and after the loop:
  :func:`bracket_replica`): one run of the replica's plant, controller and recorder.
"""

import os
import sys
import tempfile
from typing import List, Sequence

from truss_bench.roles import lockstep_requests
from truss_runtime.processes import NodeProcess, status_path_for


def start_role(role: str, args: Sequence[str], directory: str) -> NodeProcess:
    """Start the process of ``role`` with ``args``; its log and status file in ``directory``."""
    log = os.path.join(directory, f'{role}.log')
    proc = NodeProcess.from_command(role, [sys.executable, '-m', 'truss_bench.roles', role,
                                           *args], log, status_path_for(log))
    proc.start()
    return proc


def stop_role(proc: NodeProcess, **labels) -> dict:
    """Stop a role's process (if still running) and return what it reported.

    The ``labels``, its exit code, its counters (from its status file: none if it was killed)
    and the last lines of its log (``stderr_tail``).
    """
    code = proc.stop()
    return {**labels, 'exit_code': code, **proc.status().get('counters', {}),
            'stderr_tail': proc.log_tail(3).strip().splitlines()}


def start_echo(executor: str, directory: str) -> NodeProcess:
    """Start the echo process spun by ``executor`` (a key of ``probes.EXECUTORS``).

    It spins as the project's nodes do (``spin_node``: ``spin_once(timeout_sec=0.1)`` in a
    loop that polls the stop flag), not by ``executor.spin()``: with rclpy 7.1.5's
    EventsExecutor that received nothing here, used a full core and ignored SIGINT.
    """
    return start_role('echo', ['--executor', executor], directory)


def measure_lockstep_replica(states: int, decimation: int, timeout: float = 600.0,
                             recorder_timeout: float = 10.0) -> dict:
    """Run the replica once: ``states`` plant steps, a request every ``decimation``.

    In the processes and start order of ``run_experiment`` (recorder, controller, plant).
    The plant has ``timeout`` seconds, the recorder ``recorder_timeout`` more to take the
    rest (it ends when it has every message; one it lost is an ``error``).
    ``loop_seconds`` is measured as section 2 measures the loop: from the first to the last
    state received by the recorder; ``us_per_step`` is that over the control steps.
    """
    size = ['--states', str(states), '--decimation', str(decimation)]
    requests = lockstep_requests(states, decimation)
    with tempfile.TemporaryDirectory(prefix='bench_replica_') as directory:
        load_before = list(os.getloadavg())
        processes = {}
        finished = {}
        try:
            for name, args in (('recorder', size), ('controller', []), ('plant', size)):
                processes[name] = start_role(f'replica-{name}', args, directory)
            finished['plant'] = processes['plant'].wait(timeout)
            finished['recorder'] = processes['recorder'].wait(recorder_timeout)
        finally:
            ended = {name: stop_role(p) for name, p in processes.items()}
        recorder = processes['recorder'].status()
    received = recorder.get('counters', {})
    loop_ns = recorder.get('loop_ns')
    result = {'states_expected': states, 'control_steps': requests,
              'received': received, 'load_average_before': load_before,
              'exit_codes': {k: e['exit_code'] for k, e in ended.items()},
              'plant_counters': {k: v for k, v in ended['plant'].items()
                                 if k not in ('exit_code', 'stderr_tail')},
              'controller_counters': {k: v for k, v in ended['controller'].items()
                                      if k not in ('exit_code', 'stderr_tail')},
              'loop_seconds': None if loop_ns is None else loop_ns * 1e-9,
              'us_per_step': None if not loop_ns else loop_ns * 1e-3 / requests}
    if not finished.get('plant'):
        result['error'] = f'the plant did not finish within {timeout:g} s'
    elif not finished.get('recorder'):
        result['error'] = (f'the recorder did not get every message within '
                           f'{recorder_timeout:g} s of the plant\'s end')
    if 'error' in result:
        result['error'] += (f' (recorder received {received}; expected {states} states, '
                            f'{requests} commands and statuses)')
    failed = {k: e['stderr_tail'] for k, e in ended.items() if e['exit_code'] != 0}
    if failed:
        result['stderr_tails'] = failed
        result.setdefault('error', f'exit codes {result["exit_codes"]}')
    return result


def bracket_replica(runs: List[dict]) -> dict:
    """Return the replica's number for a loop run between ``runs`` (one before, one after).

    The mean of their ``us_per_step``, which follows a load that drifts during the loop (the
    machine is shared); None if any run failed.
    """
    errors = [r.get('error') or 'no loop time' for r in runs
              if r.get('error') or not r.get('us_per_step')]
    mean = None if errors else sum(r['us_per_step'] for r in runs) / len(runs)
    return {'runs': runs, 'us_per_step': mean, 'error': '; '.join(errors) or None}
