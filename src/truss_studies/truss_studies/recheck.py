"""Recheck a recorded run: recompute its force commands with the controller core.

Every recorded state that a recorded command answers (the command's ``step`` names the state)
goes, in the order of the commands, through
:meth:`~fuzzy_fl_controller.core.controller.Controller.compute` and the node's rule for a
force that is not finite (:func:`~fuzzy_fl_controller.core.safety.checked_output`: the safe
command, zero force), and the recomputed forces are compared with the recorded ones. The
controller is built from the run's own parameters (MCAP metadata ``run_parameters``) or from
another parameter file, plus overrides: so a log (from hardware, say) can be checked against
a new tuning. The node's state check (``state_bounds``) is not applied.

Lockstep: a repeated request is answered with the same command without a control step, so a
step that is commanded more than once is computed once (every copy is compared with it).
Realtime: every command is one control step (the timer may sample the same newest state
twice), so each is computed. ``scripts/recheck`` is the command.
"""

import math
from typing import Dict, List, Optional

import numpy as np

from fuzzy_fl_controller.core.safety import checked_output
from truss_plant.parameters import DRIVER_NODE_PARAMS
from truss_runtime import param_files
from truss_studies import scenario
from truss_studies.run_log import RunLog, read_run

DEFAULT_TOLERANCE = 1e-12


class RecheckError(ValueError):
    """The log or the parameters cannot be rechecked; the message says why."""


def run_parameter_tree(log: RunLog, params_file: Optional[str],
                       overrides: List[str]) -> (dict, str):
    """Return (parameter tree, where it came from): ``--params`` if given, else the run's own."""
    if params_file is not None:
        tree, source = param_files.load_parameter_file(params_file), params_file
    else:
        text = log.metadata.get('run_parameters', {}).get('yaml')
        if text is None:
            raise RecheckError(f"{log.path} has no 'run_parameters' metadata; give --params")
        tree = param_files.parse_parameter_text(text, f'{log.path} run_parameters')
        source = f"{log.path} (metadata 'run_parameters')"
    if overrides:
        tree = param_files.apply_overrides(tree, overrides)
        source += ' with ' + ', '.join(overrides)
    return tree, source


def time_mode(log: RunLog, tree: dict) -> str:
    """Return the run's time mode: metadata 'run', else the parameters (default lockstep)."""
    mode = log.metadata.get('run', {}).get('time_mode')
    if mode is None:
        params = param_files.node_parameters(tree, scenario.CONTROLLER_NODE)
        mode = params.get('time_mode', 'lockstep')
    return mode


def recheck(path: str, params_file: Optional[str] = None, overrides: List[str] = (),
            tolerance: float = DEFAULT_TOLERANCE, namespace: Optional[str] = None) -> Dict:
    """Recompute the commands of a recorded run and compare them with the recorded ones.

    Parameters
    ----------
    path : str
        The MCAP file.
    params_file : str, optional
        Parameter file of the controller; None: the run's own (metadata ``run_parameters``).
    overrides : sequence of str
        ``NODE.PARAM=VALUE`` items applied to those parameters.
    tolerance : float
        Largest accepted |recomputed - recorded| force.
    namespace : str, optional
        The pair to recheck; None: the default namespace, as
        :func:`~truss_studies.run_log.read_run` reads it.

    Returns
    -------
    dict
        The report. Keys: file, namespace, warning (None, or what an unfinished file lacks),
        parameters (their source), time_mode, mode, compared (commands compared), computed
        (compute() calls), unmatched (commands whose state is not in the log),
        max_abs_delta, tolerance, within_tolerance, first_divergence (None or step, tau,
        recorded, recomputed, delta).

    Raises
    ------
    RecheckError
        If the file cannot be read, has no parameters and none are given, or no recorded
        command answers a recorded state.
    """
    try:
        log = read_run(path, namespace)
    except OSError as exc:
        raise RecheckError(f'cannot read {path}: {exc.strerror}') from None
    tree, source = run_parameter_tree(log, params_file, list(overrides))
    _, controller = scenario.configs_from_tree(tree, DRIVER_NODE_PARAMS)  # plant or driver log
    lockstep = time_mode(log, tree) == 'lockstep'

    states = log.states
    index_of_step: Dict[int, int] = {}
    for i, step in enumerate(states['step'].astype(np.int64)):
        index_of_step.setdefault(int(step), i)       # a re-sent state is the same state
    computed: Dict[int, float] = {}
    compared = calls = unmatched = 0
    max_delta = 0.0
    first = None
    for step, recorded in zip(log.commands['step'].astype(np.int64), log.commands['force']):
        step, recorded = int(step), float(recorded)
        i = index_of_step.get(step)
        if i is None:
            unmatched += 1
            continue
        if lockstep and step in computed:
            recomputed = computed[step]
        else:
            recomputed = checked_output(controller, controller.compute(
                float(states['x'][i]), float(states['x_dot'][i]))).force
            computed[step] = recomputed
            calls += 1
        delta = abs(recomputed - recorded)
        if math.isnan(delta):
            delta = math.inf
        compared += 1
        max_delta = max(max_delta, delta)
        if first is None and delta > tolerance:
            first = dict(step=step, tau=float(states['tau'][i]), recorded=recorded,
                         recomputed=recomputed, delta=delta)
    if compared == 0:
        raise RecheckError(f'{path}: no recorded command answers a recorded state '
                           f"({len(log.commands['step'])} commands, "
                           f"{len(states['step'])} states)")
    return dict(file=path, namespace=log.namespace, warning=log.warning, parameters=source,
                time_mode='lockstep' if lockstep else 'realtime',
                mode=controller.config.mode, compared=compared, computed=calls,
                unmatched=unmatched, max_abs_delta=max_delta, tolerance=tolerance,
                within_tolerance=first is None, first_divergence=first)


def format_report(report: Dict) -> str:
    """Return the report of :func:`recheck` as ``scripts/recheck`` prints it."""
    lines = [f"recheck {report['file']}"
             + (f" (namespace {report['namespace']})" if report['namespace'] != '/' else ''),
             f"  parameters: {report['parameters']} (mode {report['mode']}, "
             f"{report['time_mode']})",
             f"  compared: {report['compared']} commands ({report['computed']} control steps"
             + (f", {report['unmatched']} commands without their state" if report['unmatched']
                else '') + ')',
             f"  max |du|: {report['max_abs_delta']:.6g} (tolerance {report['tolerance']:g})"]
    d = report['first_divergence']
    if d is None:
        lines.append('  first divergence: none: the recorded commands are reproduced')
    else:
        lines.append(f"  first divergence: step {d['step']}, tau {d['tau']:.6g}: recorded "
                     f"{d['recorded']:.17g}, recomputed {d['recomputed']:.17g} "
                     f"(|du| = {d['delta']:.6g})")
    return '\n'.join(lines)
