"""The closed loop over ROS 2, each node its own process: what ``scripts/run_experiment`` does.

:func:`run` starts the processes an :class:`~truss_bringup.experiment.Experiment` describes
(found through the ament index, as ``ros2 run`` finds them), each with its log in
``DIR/<name>.log``, and lets the plant simulate its periods: it exits when done
(``shutdown_when_done``), once its subscribers acknowledged its last states. Then it stops
the other processes with SIGINT (:func:`truss_runtime.processes.stop_run`: in lockstep the
recorder, then the controller; in realtime the recorder last; the recorder drains what is
still on its way), computes ``trajectory.csv`` and ``metrics.json`` from the recording and
prints one summary line.

What it learns from the nodes comes from their status files (:mod:`truss_runtime.status`),
never from their logs: the plant's progress, the live view's address, and the reason of a
node's fault. A process that exits early, a non-zero exit, a timeout or (lockstep) a message
missing from the recording make the run fail: exit code 1, each failure on stderr naming the
process, with the last lines of its log; so does a write of the runner's own files that fails
(``trajectory.csv``, ``metrics.json``: a full disk, a file size limit), naming the file. A run
that cannot start (bad parameters, an existing recording, a missing executable, a run
directory that cannot be written) exits with code 2 before any process starts.

A plant whose state diverges takes its fault path: the run fails naming it and the tau
(``truss_plant exited with code 1: ... the truss diverged at step K, tau = ...``), and
metrics.json, of the states before, says ``"diverged": true`` with the tau of the plant's
status file (``diverged``), as ``scripts/simulate`` does.
"""

import os
import signal
import sys
import time
from typing import Any, List, Mapping, Optional, Sequence

from fuzzy_fl_controller.core.metrics import compute_metrics
from truss_bringup.experiment import (
    LIVE_NODE,
    RECORDER_NODE,
    Experiment,
    describe,
    exit_report,
    prepare,
)
from truss_runtime.processes import NodeProcess, stop_run
from truss_runtime.signals import raise_keyboard_interrupt
from truss_runtime.status import read_status
from truss_studies.outputs import write_outputs
from truss_studies.run_log import read_run
from truss_studies.scenario import CONTROLLER_NODE

__all__ = ['run', 'run_experiment']


def run_experiment(out: str, periods: float, params: Optional[str] = None,
                   overrides: Sequence[str] = (), mode: str = 'lockstep',
                   plant: str = 'plant_node', live: Optional[int] = None, namespace: str = '/',
                   progress: bool = True, timeout: float = 3600.0,
                   live_access: Optional[Mapping[str, Any]] = None) -> int:
    """Describe a run (:func:`~truss_bringup.experiment.describe`) and :func:`run` it.

    ``live_access``: the live bridge's address and switches (``describe``'s ``live_access``).

    Returns the exit code of ``scripts/run_experiment``: 0, 1 (the run failed) or 2 (it
    could not start: the reason on stderr).
    """
    try:
        experiment = describe(out, params, overrides, mode, periods, plant, live, namespace,
                              live_access=live_access)
    except ValueError as exc:
        print(f'run_experiment: error: {exc}', file=sys.stderr)
        return 2
    return run(experiment, progress, timeout)


def run(experiment: Experiment, progress: bool = True, timeout: float = 3600.0) -> int:
    """Start, supervise and stop the processes of ``experiment``; write the run's files.

    ``progress`` shows the simulated tau on stderr; ``timeout`` (wall seconds) ends a run
    that takes longer. Returns 0, 1 (failed) or 2 (could not start).
    """
    exp = experiment
    try:
        processes = [NodeProcess(p.name, p.package, p.executable, p.ros_arguments(),
                                 os.path.join(exp.out, f'{p.name}.log'))
                     for p in exp.processes]
        prepare(exp)
    except OSError as exc:          # an existing recording, a missing executable, no room
        print(f'run_experiment: error: {exc}', file=sys.stderr)
        return 2
    handlers = {sig: signal.signal(sig, raise_keyboard_interrupt)   # Ctrl-C and SIGTERM
                for sig in (signal.SIGINT, signal.SIGTERM)}           # end the run
    start = time.monotonic()
    try:
        failures = _supervise(exp, processes, progress, timeout, start)
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
    failures += _outputs(exp, failures, start)
    for f in failures:
        print(f'run_experiment: FAILED: {f}', file=sys.stderr)
        for p in processes:
            if f.startswith(p.name):
                print(f'--- last lines of {p.log_path}:\n{p.log_tail()}', file=sys.stderr)
    return 1 if failures else 0


def _supervise(exp: Experiment, processes: List[NodeProcess], progress: bool,
               timeout: float, start: float) -> List[str]:
    """Run until the plant exits (or a failure), stop everything; return the failures."""
    plant = next(p for p in processes if p.name == exp.final_process)
    others = [p for p in processes if p is not plant]
    status = {p.name: p.status_file for p in exp.processes}
    failures: List[str] = []
    shown = live_shown = ''
    try:
        for p in processes:
            p.start()
        while plant.poll() is None:          # the plant exits once the periods are simulated
            time.sleep(0.1)
            dead = [p for p in others if p.poll() is not None]
            if dead:
                failures += [exit_report(p.name, p.poll(), read_status(status[p.name]),
                                         early=True) for p in dead]
                break
            if time.monotonic() - start > timeout:
                failures.append(f'timed out after {timeout:g} s')
                break
            if LIVE_NODE in status and not live_shown:
                live_shown = read_status(status[LIVE_NODE]).get('address', '')
                if live_shown:
                    print(f'\rlive view: {live_shown} (Foxglove: Open connection, Foxglove '
                          'WebSocket)', file=sys.stderr, flush=True)
            now = read_status(status[plant.name]).get('progress')
            if progress and now:
                text = f"tau {now['tau']:.1f} of {now['tau_end']:.1f}"
                if text != shown:
                    shown = text
                    print(f'\r{exp.time_mode}: {shown}', end='', file=sys.stderr, flush=True)
        if plant.poll() not in (None, 0):
            failures.append(exit_report(plant.name, plant.poll(), read_status(status[plant.name])))
    except KeyboardInterrupt:
        failures.append('interrupted')
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):    # stopping escalates by itself
            signal.signal(sig, signal.SIG_IGN)
        if progress:
            print(file=sys.stderr)
        by_name = {p.name: p for p in processes}
        codes = stop_run(plant, by_name[CONTROLLER_NODE], by_name[RECORDER_NODE],
                         exp.lockstep, [p for p in others
                                        if p.name not in (CONTROLLER_NODE, RECORDER_NODE)])
        for name, code in codes.items():                # in the order they stopped
            if code != 0 and not any(f.startswith(name) for f in failures):
                failures.append(exit_report(name, code, read_status(status[name])))
    return failures


def _outputs(exp: Experiment, failures: List[str], start: float) -> List[str]:
    """Read the recording: trajectory.csv, metrics.json, the summary line; return losses."""
    if not os.path.exists(exp.recording):
        return [] if failures else [f'no recording at {exp.recording}']
    try:
        log = read_run(exp.recording, exp.namespace)
    except (ValueError, OSError) as exc:      # not MCAP, nothing of the namespace, unreadable
        return [] if failures else [f'recording unreadable: {exc}']
    losses = []
    traj = log.trajectory()
    if len(traj.x):            # a plant that diverged says where in its status file
        diverged = read_status(exp.process(exp.final_process).status_file).get('diverged')
        metrics = compute_metrics(traj.x, traj.force, exp.controller.config.x_desired[0],
                                  diverged['tau'] if diverged else None)
        try:
            write_outputs(exp.out, traj, metrics, exp.parameters_yaml)
        except OSError as exc:         # a full disk, a file size limit: said, as the others
            losses.append(f'cannot write the outputs of the run: {exc}')
    n_states, n_commands = log.steps_recorded()
    print(f'{n_states} states, {n_commands} commands recorded in '
          f'{time.monotonic() - start:.1f} s: {exp.recording}')
    if exp.lockstep and exp.steps and not failures and (
            n_states != exp.steps or n_commands != exp.commands):
        losses.append(f'messages lost: {n_states} of {exp.steps} states, {n_commands} of '
                      f'{exp.commands} commands recorded')
    return losses


if __name__ == '__main__':       # python -m truss_bringup.run_experiment: the command
    from truss_bringup.tools.run_experiment import main
    sys.exit(main())
