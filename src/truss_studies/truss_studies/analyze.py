"""Analysis of recorded runs: metrics, figures and a Markdown index (``scripts/analyze``).

Per run (named by its control mode, or by the file stem when the mode is unknown; ``_hw``
appended for a driver_node run with simulated hardware imperfections; a repeated name gets a
suffix _2, _3, ...): DIR/<run>/metrics.json with the keys scripts/simulate
writes (:func:`fuzzy_fl_controller.core.metrics.compute_metrics` of the recorded states, x_d from
the run's parameters) and DIR/<run>/x_u.png (x(τ) and u(τ)); for an uncontrolled run (mode
'off') also its phase portrait, its Poincaré section at the forcing period and the potential
V(x) with the equilibria of the unforced truss. Across runs: the paper's Figures 3 (FL) and
4 (fuzzy FL), stabilization of x and control action u side by side, when such runs are
given, and the tracking error of every controlled run on one logarithmic axis. DIR/index.md
shows the figures and a table of every run's metrics (:func:`metrics_table`).

Mode, time mode and parameters come from the MCAP metadata records 'run' and
'run_parameters' (a parameter file, else the built-in paper case, for logs without them).
No rclpy: the files are read through :mod:`truss_studies.run_log`.
"""

from dataclasses import dataclass
import json
import os
from typing import Dict, List, Optional

import numpy as np

from fuzzy_fl_controller.core.closed_loop import Trajectory, theorem_numbers
from fuzzy_fl_controller.core.controller import Controller
from fuzzy_fl_controller.core.metrics import METRIC_KEYS, compute_metrics
from truss_plant.core.model import PlantConfig, potential, unforced_equilibria
from truss_plant.hardware.adapter import ADAPTER_PARAMS
from truss_plant.parameters import DRIVER_NODE_PARAMS
from truss_runtime import param_files
from truss_studies import scenario
from truss_studies.figures import pyplot, save_figure
from truss_studies.run_log import RunLog, read_run

FIGURE_DPI = 110


@dataclass
class AnalyzedRun:
    """One recorded run with what the analysis derived from it."""

    name: str
    path: str
    mode: Optional[str]
    time_mode: str
    plant: PlantConfig
    controller: Controller
    traj: Trajectory
    steps: np.ndarray
    metrics: Dict[str, float]
    figures: Dict[str, str]     # caption -> path relative to the output directory
    warning: Optional[str] = None   # what an unfinished file lacks

    @property
    def x_desired(self) -> float:
        """The set point x_d of the run."""
        return self.controller.config.x_desired[0]

    @property
    def controlled(self) -> bool:
        """Whether the run is controlled (mode not 'off')."""
        return self.mode != 'off'


# ----------------------------------------------------------------- loading


def _parameter_tree(log: RunLog, params_file: Optional[str]) -> dict:
    text = log.metadata.get('run_parameters', {}).get('yaml')
    if text is not None:
        return param_files.parse_parameter_text(text, f'{log.path} run_parameters')
    return param_files.load_parameter_file(params_file)


def load_run(path: str, params_file: Optional[str] = None,
             namespace: Optional[str] = None) -> AnalyzedRun:
    """Read and evaluate one run file.

    Parameters
    ----------
    path : str
        The MCAP file.
    params_file : str, optional
        Parameter file for a log without 'run_parameters' metadata (default: the paper case).
    namespace : str, optional
        The pair to read; default: ``/truss/...``.

    Returns
    -------
    AnalyzedRun
        With its metrics (and Theorem 1's numbers for a complete lockstep run without
        hardware imperfections); its name is not yet made unique (:func:`unique_names`).
    """
    if not os.path.isfile(path):
        raise ValueError(f'{path}: no such file')
    log = read_run(path, namespace)
    traj = log.trajectory()
    if len(traj.x) == 0:
        raise ValueError(f'{path}: no /truss/state message recorded')
    tree = _parameter_tree(log, params_file)
    plant, controller = scenario.configs_from_tree(tree, DRIVER_NODE_PARAMS)  # plant or driver log
    if 'run_parameters' in log.metadata:
        mode = controller.config.mode
    elif len(log.status['mode']):
        mode = str(log.status['mode'][0])       # the controller said so in its status
    else:
        mode = None
    plant_params = param_files.node_parameters(tree, scenario.PLANT_NODE)
    time_mode = log.metadata.get('run', {}).get('time_mode',
                                                plant_params.get('time_mode', 'unknown'))
    steps = np.sort(log.states['step'].astype(np.int64), kind='stable')
    metrics = compute_metrics(traj.x, traj.force, controller.config.x_desired[0])
    stem = os.path.splitext(os.path.basename(path))[0]
    name = mode or stem
    hardware = any(plant_params.get(spec.name, spec.default) != spec.default
                   for spec in ADAPTER_PARAMS)
    if hardware:
        name += '_hw'          # driver_node with simulated hardware imperfections
    elif time_mode == 'lockstep' and np.array_equal(steps, np.arange(len(steps))):
        metrics.update(theorem_numbers(traj, plant, controller.config))  # docs/theorem.md
    return AnalyzedRun(name, path, mode, time_mode, plant, controller, traj, steps,
                       metrics, {}, log.warning)


def unique_names(runs: List[AnalyzedRun]) -> None:
    """Give repeated run names the suffixes _2, _3, ..."""
    seen: Dict[str, int] = {}
    for run in runs:
        n = seen.get(run.name, 0) + 1
        seen[run.name] = n
        if n > 1:
            run.name = f'{run.name}_{n}'


# ----------------------------------------------------------------- figures


def _save(fig, out_dir: str, rel: str) -> str:
    """Write ``fig`` to ``out_dir``/``rel`` and return ``rel``."""
    save_figure(fig, os.path.join(out_dir, rel), FIGURE_DPI)
    return rel


def plot_x_u(run: AnalyzedRun, out_dir: str) -> str:
    """Plot x(τ) with x_d, and u(τ), one above the other; return the figure's path."""
    plt = pyplot()
    fig, (ax_x, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(8, 5.5))
    ax_x.plot(run.traj.tau, run.traj.x, lw=0.8, label='x')
    ax_x.axhline(run.x_desired, color='k', ls='--', lw=0.8, label=f'x_d = {run.x_desired:g}')
    ax_x.set_ylabel('x')
    ax_x.legend(loc='upper right')
    ax_x.set_title(f'{run.name}: {os.path.basename(run.path)} ({run.time_mode})')
    ax_u.plot(run.traj.tau, run.traj.force, lw=0.8, color='tab:red')
    ax_u.set_xlabel('τ')
    ax_u.set_ylabel('u')
    fig.tight_layout()
    return _save(fig, out_dir, os.path.join(run.name, 'x_u.png'))


def plot_paper_figure(run: AnalyzedRun, number: int, title: str,
                      uncontrolled: Optional[AnalyzedRun], out_dir: str) -> str:
    """Plot the paper's Figure 3 or 4: (a) stabilization of x, (b) control action u."""
    plt = pyplot()
    fig, (ax_x, ax_u) = plt.subplots(1, 2, figsize=(11, 4))
    if uncontrolled is not None:
        ax_x.plot(uncontrolled.traj.tau, uncontrolled.traj.x, color='0.7', lw=0.7,
                  label=f'uncontrolled ({uncontrolled.name})')
    ax_x.plot(run.traj.tau, run.traj.x, lw=0.9, label=f'controlled ({run.name})')
    ax_x.axhline(run.x_desired, color='k', ls='--', lw=0.8, label=f'x_d = {run.x_desired:g}')
    ax_x.set(xlabel='τ', ylabel='x', title='(a) Stabilization of x')
    ax_x.legend(loc='lower right', fontsize='small')
    ax_u.plot(run.traj.tau, run.traj.force, lw=0.9, color='tab:red')
    ax_u.set(xlabel='τ', ylabel='u', title='(b) Control action u')
    fig.suptitle(f'Figure {number}: {title}')
    fig.tight_layout()
    return _save(fig, out_dir, f'figure{number}_{run.mode}.png')


def plot_tracking_error(runs: List[AnalyzedRun], out_dir: str) -> str:
    """Plot |x - x_d| of every controlled run on one logarithmic axis."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for run in runs:
        error = np.abs(run.traj.x - run.x_desired)
        ax.semilogy(run.traj.tau, np.maximum(error, 1e-16), lw=0.8, label=run.name)
    ax.set(xlabel='τ', ylabel='|x − x_d|', title='Tracking error')
    ax.legend(title='mode')
    ax.grid(True, which='major', alpha=0.3)
    fig.tight_layout()
    return _save(fig, out_dir, 'tracking_error.png')


def poincare_points(run: AnalyzedRun) -> np.ndarray:
    """Return (x, x') at τ = 2πn/Ω: every 2 plant_rate_factor steps (h = π/(rate Ω))."""
    per_period = 2.0 * run.plant.plant_rate_factor
    period_steps = int(round(per_period))
    if abs(per_period - period_steps) > 1e-9 * per_period:
        raise ValueError(f'{run.path}: the step h does not divide the forcing period '
                         f'({per_period:g} steps per period)')
    on_section = run.steps % period_steps == 0
    return np.column_stack([run.traj.x[on_section], run.traj.x_dot[on_section]])


def plot_uncontrolled(run: AnalyzedRun, out_dir: str) -> Dict[str, str]:
    """Plot the phase portrait, Poincaré section and potential of an uncontrolled run."""
    plt = pyplot()
    figures = {}
    fig, ax = plt.subplots(figsize=(6, 5))
    ax.plot(run.traj.x, run.traj.x_dot, lw=0.5)
    ax.plot(run.traj.x[0], run.traj.x_dot[0], 'go', label='start')
    ax.set(xlabel='x', ylabel="x'", title=f'{run.name}: phase portrait')
    ax.legend()
    figures['phase portrait'] = _save(fig, out_dir, os.path.join(run.name,
                                                                 'phase_portrait.png'))

    points = poincare_points(run)
    fig, ax = plt.subplots(figsize=(6, 5))
    ax.plot(points[:, 0], points[:, 1], 'k.', ms=4)
    ax.set(xlabel='x', ylabel="x'", title=f'{run.name}: Poincaré section τ = 2πn/Ω '
                                          f'({len(points)} points)')
    figures['Poincaré section'] = _save(fig, out_dir, os.path.join(run.name, 'poincare.png'))

    p = run.plant.truss
    equilibria = unforced_equilibria(p.theta, p.alpha2, p.alpha3, p.b)
    reach = max([abs(x) for x, _ in equilibria] + [float(np.max(np.abs(run.traj.x)))])
    xs = np.linspace(-1.1 * reach, 1.1 * reach, 801)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(xs, [potential(x, p.theta, p.alpha2, p.alpha3, p.b) for x in xs], lw=1.0)
    for label, stable, style in (('stable equilibrium', True, 'o'),
                                 ('unstable equilibrium', False, 'x')):
        eq = [x for x, s in equilibria if s == stable]
        ax.plot(eq, [potential(x, p.theta, p.alpha2, p.alpha3, p.b) for x in eq], style,
                color='tab:red', ms=7, label=label, ls='none')
    lo, hi = float(np.min(run.traj.x)), float(np.max(run.traj.x))
    ax.axvspan(lo, hi, color='0.9', zorder=0, label='range of x in the run')
    ax.set(xlabel='x', ylabel='V(x)', title=f'Potential of the truss (θ = {p.theta:g})')
    ax.legend(fontsize='small')
    fig.tight_layout()
    figures['potential'] = _save(fig, out_dir, os.path.join(run.name, 'potential.png'))
    return figures


# ----------------------------------------------------------------- tables and index


def _cell(value) -> str:
    return str(value) if isinstance(value, int) else f'{value:.4g}'


def metrics_table(runs: List[AnalyzedRun]) -> str:
    """Return a Markdown table: one row per run, the metric columns of scripts/simulate."""
    lines = ['| run | mode | time mode | samples | ' + ' | '.join(METRIC_KEYS) + ' |',
             '|---|---|---|---|' + '---|' * len(METRIC_KEYS)]
    for run in runs:
        lines.append(f'| {run.name} | {run.mode or "?"} | {run.time_mode} | {len(run.traj.x)} '
                     '| ' + ' | '.join(_cell(run.metrics[k]) for k in METRIC_KEYS) + ' |')
    return '\n'.join(lines)


def write_index(runs: List[AnalyzedRun], overall: Dict[str, str], out_dir: str) -> str:
    """Write DIR/index.md (the metrics table, then every figure) and return its path."""
    lines = ['# Recorded runs', '', metrics_table(runs), '',
             'Metrics over the last half of the samples (error = x − x_d), '
             'snap_through_count over the whole run, as scripts/simulate computes them.', '',
             '| run | file |', '|---|---|']
    lines += [f'| {run.name} | `{run.path}` |' for run in runs]
    if overall:
        lines += ['', '## Comparison', '']
        for caption, rel in overall.items():
            lines += [f'### {caption}', '', f'![{caption}]({rel})', '']
    for run in runs:
        lines += ['', f'## {run.name}', '',
                  f'`{run.path}`: mode {run.mode or "unknown"}, {run.time_mode}, '
                  f'{len(run.traj.x)} samples up to τ = {run.traj.tau[-1]:.4g}; '
                  f'[metrics.json]({run.name}/metrics.json)', '']
        for caption, rel in run.figures.items():
            lines += [f'![{run.name}: {caption}]({rel})', '']
    path = os.path.join(out_dir, 'index.md')
    with open(path, 'w', encoding='utf-8') as f:
        f.write('\n'.join(lines).rstrip() + '\n')
    return path


# ----------------------------------------------------------------- the whole analysis


def load_runs(paths: List[str], params_file: Optional[str] = None,
              namespace: Optional[str] = None) -> List[AnalyzedRun]:
    """Read and evaluate every run file (:func:`load_run`), names made unique."""
    runs = [load_run(p, params_file, namespace) for p in paths]
    unique_names(runs)
    return runs


def write_analysis(runs: List[AnalyzedRun], out_dir: str) -> str:
    """Write every run's metrics and figures, the figures across runs and DIR/index.md.

    Returns the path of the index.
    """
    os.makedirs(out_dir, exist_ok=True)
    for run in runs:
        run_dir = os.path.join(out_dir, run.name)
        os.makedirs(run_dir, exist_ok=True)
        with open(os.path.join(run_dir, 'metrics.json'), 'w', encoding='utf-8') as f:
            json.dump(run.metrics, f, indent=2)
            f.write('\n')
        run.figures['x(τ) and u(τ)'] = plot_x_u(run, out_dir)
        if not run.controlled:
            run.figures.update(plot_uncontrolled(run, out_dir))
    overall: Dict[str, str] = {}
    uncontrolled = next((r for r in runs if not r.controlled), None)
    for number, mode, title in ((3, 'fl', 'controller performance without fuzzy '
                                 'compensation (FL)'),
                                (4, 'fuzzy', 'controller performance with fuzzy '
                                 'compensation (fuzzy FL)')):
        run = next((r for r in runs if r.mode == mode), None)
        if run is not None:
            overall[f'Figure {number}: {title}'] = plot_paper_figure(run, number, title,
                                                                     uncontrolled, out_dir)
    controlled = [r for r in runs if r.controlled]
    if controlled:
        overall['Tracking error of the controlled runs'] = plot_tracking_error(
            controlled, out_dir)
    return write_index(runs, overall, out_dir)
