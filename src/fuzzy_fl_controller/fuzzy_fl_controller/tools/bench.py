"""scripts/bench: benchmarks against the floor; writes bench/results.json and prints tables.

    bench [--sections KEY ...] [--periods P] [--sizes M ...] [--repeat R] [--jobs J]
          [--methods RK45 DOP853 ...] [--quick] [--out FILE]

Sections are functions registered in ``BENCHMARKS`` (key, title, run, table); each run writes
its own key into the JSON (results of sections not run are kept), next to the machine state
(load average, CPU count and model, Python/numpy/scipy versions). Implemented:

* ``core`` (section 4, the core alone): paper runs per second (config/paper.yaml, mode fuzzy,
  40 forcing periods) of the scalar core (closed_loop.simulate), of the vectorized batch
  engine at M = 1, 100, 1000, 10000 scenarios per call and over ``--jobs`` processes, and of
  scipy.integrate.solve_ivp closed loops (the force held over each control interval, so
  integrated interval by interval) at the tolerance that matches the RK4's trajectory error.

Sections 1-3 (middleware round trip, lockstep loop, realtime jitter) need ROS and are to be
added as further ``@benchmark`` functions.
"""

import argparse
from dataclasses import dataclass
import datetime
import json
import math
import os
import platform
import subprocess
import sys
import time
from typing import Callable, Dict, List, Optional

import numpy as np

from fuzzy_fl_controller import batch
from fuzzy_fl_controller.closed_loop import check_compatible, simulate
from fuzzy_fl_controller.control_law import FuzzyFeedbackLinearization
from truss_plant.model import PlantConfig, restoring_force

ROOT = os.environ.get('TRUSS_FUZZY_FL_ROOT') or os.getcwd()
PAPER_YAML = os.path.join(ROOT, 'config', 'paper.yaml')


@dataclass(frozen=True)
class Benchmark:
    """One section: ``run(options) -> dict`` (JSON-able) and ``table(result) -> str``."""

    key: str
    title: str
    run: Callable[[argparse.Namespace], dict]
    table: Callable[[dict], str]


BENCHMARKS: List[Benchmark] = []


def benchmark(key: str, title: str, table: Callable[[dict], str]):
    """Decorator registering ``run`` as the section ``key``."""
    def register(run):
        BENCHMARKS.append(Benchmark(key, title, run, table))
        return run
    return register


def machine_state() -> dict:
    """What the numbers depend on: load, CPUs, versions."""
    state = {'timestamp': datetime.datetime.now().astimezone().isoformat(timespec='seconds'),
             'load_average': list(os.getloadavg()), 'cpu_count': os.cpu_count(),
             'cpu_model': _cpu_model(), 'platform': platform.platform(),
             'python': platform.python_version(), 'numpy': np.__version__}
    try:
        import scipy
        state['scipy'] = scipy.__version__
    except ImportError:
        state['scipy'] = None
    try:
        state['git_commit'] = subprocess.run(
            ['git', '-C', ROOT, 'rev-parse', '--short', 'HEAD'], capture_output=True,
            text=True, timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        state['git_commit'] = None
    return state


def _cpu_model() -> Optional[str]:
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as f:
            for line in f:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def _best_of(repeat: int, func: Callable[[], object]) -> float:
    """Smallest wall time of ``repeat`` calls (the least disturbed by other load)."""
    best = math.inf
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        func()
        best = min(best, time.perf_counter() - t0)
    return best


# ----------------------------------------------------------------- section 4: the core alone


def ivp_closed_loop(plant: PlantConfig, controller: FuzzyFeedbackLinearization,
                    periods: float, method: str, rtol: float, atol: float):
    """The sampled closed loop with scipy.integrate.solve_ivp as the plant integrator.

    Same timing as closed_loop.simulate: u from the state at every control instant, held
    over the control interval, which solve_ivp integrates on its own (the right-hand side
    jumps at the instants), with the samples at the plant steps from its dense output.
    Returns (x, x', force, number of right-hand-side evaluations), samples k = 0 .. N - 1.
    """
    from scipy.integrate import solve_ivp
    n_dec = check_compatible(plant, controller)
    n = plant.steps_for_periods(periods)
    h = plant.step_size
    p = plant.truss
    gam, om, xi, th, a2, a3, b = p.gamma, p.omega, p.xi, p.theta, p.alpha2, p.alpha3, p.b

    def rhs(t, y, u):
        return (y[1], gam * math.sin(om * t) - xi * y[1]
                - restoring_force(y[0], th, a2, a3, b) + u)

    x, v, force = np.empty(n), np.empty(n), np.zeros(n)
    y = np.array(plant.initial_state, dtype=float)
    x[0], v[0] = y
    nfev = 0
    for k0 in range(0, n - 1, n_dec):
        u = controller.compute(float(y[0]), float(y[1])).force
        k1 = min(k0 + n_dec, n - 1)
        sol = solve_ivp(rhs, (k0 * h, k1 * h), y, method=method, rtol=rtol, atol=atol,
                        t_eval=np.arange(k0 + 1, k1 + 1) * h, args=(u,))
        if not sol.success:
            raise RuntimeError(f'solve_ivp {method} failed at tau = {k0 * h:g}: {sol.message}')
        x[k0 + 1:k1 + 1], v[k0 + 1:k1 + 1], force[k0 + 1:k1 + 1] = sol.y[0], sol.y[1], u
        y = sol.y[:, -1].copy()
        nfev += sol.nfev
    return x, v, force, nfev


def _paper_case(mode: str = 'fuzzy'):
    from fuzzy_fl_controller.tools.simulate import load_scenario
    plant, controller, _ = load_scenario(PAPER_YAML if os.path.exists(PAPER_YAML) else None,
                                         [f'fuzzy_fl_controller.mode={mode}'])
    return plant, controller.config


def _ivp_section(opts, plant, cfg) -> dict:
    """solve_ivp at matched accuracy: loosest decade tolerance with error <= the RK4's."""
    ref_method, ref_tol = 'DOP853', 1e-13
    t0 = time.perf_counter()
    ref = ivp_closed_loop(plant, FuzzyFeedbackLinearization(cfg), opts.periods, ref_method,
                          ref_tol, ref_tol * 1e-2)
    ref_seconds = time.perf_counter() - t0

    def error(x, v):
        return float(max(np.max(np.abs(x - ref[0])), np.max(np.abs(v - ref[1]))))

    rk4 = simulate(plant, FuzzyFeedbackLinearization(cfg), opts.periods)
    rk4_error = error(rk4.x, rk4.x_dot)
    fine_plant = PlantConfig(plant.truss, plant.initial_state, 8 * plant.plant_rate_factor)
    fine = simulate(fine_plant, FuzzyFeedbackLinearization(cfg), opts.periods)
    out = {'reference': {'method': ref_method, 'rtol': ref_tol, 'atol': ref_tol * 1e-2,
                         'seconds': ref_seconds,
                         'error_of_rk4_at_h_over_8': error(fine.x[::8], fine.x_dot[::8])},
           'rk4_error': rk4_error,
           'error_measure': "max over the samples k = 0..N-1 of |x - x_ref| and |x' - x_ref'|",
           'methods': {}}
    for method in opts.methods:
        tried = []
        for exponent in range(1, 13):
            tol = 10.0 ** -exponent
            t0 = time.perf_counter()
            x, v, _, nfev = ivp_closed_loop(plant, FuzzyFeedbackLinearization(cfg),
                                            opts.periods, method, tol, tol)
            seconds = time.perf_counter() - t0
            tried.append({'tol': tol, 'error': error(x, v), 'seconds': seconds, 'nfev': nfev})
            if tried[-1]['error'] <= rk4_error:
                break
        match = tried[-1]
        seconds = min(match['seconds'], _best_of(opts.repeat - 1, lambda: ivp_closed_loop(
            plant, FuzzyFeedbackLinearization(cfg), opts.periods, method, match['tol'],
            match['tol']))) if opts.repeat > 1 else match['seconds']
        out['methods'][method] = {'rtol': match['tol'], 'atol': match['tol'],
                                  'error': match['error'], 'matched': match['error'] <= rk4_error,
                                  'nfev': match['nfev'], 'seconds_per_run': seconds,
                                  'runs_per_second': 1.0 / seconds, 'tried': tried}
    return out


def core_table(r: dict) -> str:
    """The runs/s table of section 4 and the note on the solve_ivp tolerances."""
    lines = [f"case: {r['case']}",
             '| engine | scenarios per call | s per call | runs/s | ns per scenario-step |',
             '|---|---|---|---|---|']
    steps = r['steps_per_run']

    def row(name, m, seconds):
        lines.append(f'| {name} | {m} | {seconds:.3g} | {m / seconds:.4g} | '
                     f'{seconds / (m * steps) * 1e9:.3g} |')

    row('scalar core (closed_loop.simulate)', 1, r['scalar']['seconds_per_run'])
    for b in r['batch']:
        row('batch engine, 1 process', b['M'], b['seconds'])
    if r.get('batch_parallel'):
        b = r['batch_parallel']
        row(f"batch engine, {b['jobs']} processes", b['M'], b['seconds'])
    ivp = r.get('solve_ivp')
    if ivp:
        for method, m in ivp['methods'].items():
            row(f"solve_ivp {method} rtol=atol={m['rtol']:.0e}", 1, m['seconds_per_run'])
        ref = ivp['reference']
        lines.append(
            f"solve_ivp tolerances: the loosest decade whose trajectory error (max |x - x_ref|,"
            f" |x' - x_ref'| over all samples) is <= the RK4's {ivp['rk4_error']:.2g}; "
            + '; '.join(f"{k}: {m['error']:.2g} at {m['rtol']:.0e} ({m['nfev']} evaluations)"
                        + ('' if m['matched'] else ' NOT MATCHED')
                        for k, m in ivp['methods'].items())
            + f". Reference: {ref['method']} rtol={ref['rtol']:.0e} (agrees with RK4 at h/8 to"
            f" {ref['error_of_rk4_at_h_over_8']:.1g}). Both hold u over each control interval;"
            " solve_ivp restarts at each of them, which, not the tolerance, bounds its step.")
    return '\n'.join(lines)


@benchmark('core', '4. The core alone: paper runs per second', core_table)
def bench_core(opts) -> dict:
    """Section 4: scalar core, batch engine (M = sizes, and over jobs), solve_ivp."""
    from fuzzy_fl_controller.tools import sweep
    plant, cfg = _paper_case('fuzzy')
    steps = plant.steps_for_periods(opts.periods)
    result = {'case': f'config/paper.yaml, mode fuzzy, {opts.periods:g} forcing periods '
                      f'({steps} RK4 steps, {steps // 5} control samples)',
              'periods': opts.periods, 'steps_per_run': steps, 'repeat': opts.repeat}
    seconds = _best_of(opts.repeat, lambda: simulate(plant, FuzzyFeedbackLinearization(cfg),
                                                     opts.periods))
    result['scalar'] = {'seconds_per_run': seconds, 'runs_per_second': 1.0 / seconds}
    result['batch'] = []
    for m in opts.sizes:
        plants = batch.PlantBatch.from_config(plant, size=m)
        ctls = batch.ControllerBatch.from_config(cfg, size=m)
        seconds = _best_of(opts.repeat if m < 10000 else 1,
                           lambda: batch.simulate_batch(plants, ctls, opts.periods))
        result['batch'].append({'M': m, 'seconds': seconds, 'runs_per_second': m / seconds,
                                'ns_per_scenario_step': seconds / (m * steps) * 1e9})
    if opts.jobs > 1:
        m = max(opts.sizes)
        plants = batch.PlantBatch.from_config(plant, size=m)
        ctls = batch.ControllerBatch.from_config(cfg, size=m)
        parts = sweep.split(m, opts.jobs)
        t0 = time.perf_counter()
        sweep.run_chunks(batch.simulate_batch,
                         [(plants.take(p), ctls.take(p), opts.periods) for p in parts],
                         [p.stop - p.start for p in parts], opts.jobs, 'batch', show=False)
        seconds = time.perf_counter() - t0
        result['batch_parallel'] = {'M': m, 'jobs': opts.jobs, 'seconds': seconds,
                                    'runs_per_second': m / seconds}
    if opts.methods:
        result['solve_ivp'] = _ivp_section(opts, plant, cfg)
    return result


# ----------------------------------------------------------------- command line


def write_results(path: str, machine: dict, sections: Dict[str, dict]) -> None:
    """Merge ``sections`` into the JSON at ``path`` (other sections kept), with the machine."""
    doc = {}
    if os.path.exists(path):
        try:
            with open(path, encoding='utf-8') as f:
                doc = json.load(f)
        except (OSError, ValueError):
            doc = {}
    doc['machine'] = machine
    doc.setdefault('sections', {}).update(sections)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, 'w', encoding='utf-8') as f:
        json.dump(doc, f, indent=2)
        f.write('\n')


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='bench', description=__doc__.split('\n')[0])
    keys = [b.key for b in BENCHMARKS]
    parser.add_argument('--sections', nargs='+', choices=keys, default=keys)
    parser.add_argument('--periods', type=float, default=40.0,
                        help='forcing periods per run (default: 40, the paper case)')
    parser.add_argument('--sizes', type=int, nargs='+', default=[1, 100, 1000, 10000],
                        help='scenarios per batch call (default: 1 100 1000 10000)')
    parser.add_argument('--repeat', type=int, default=3, help='best of R (default: 3)')
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1,
                        help='processes for the parallel batch row (default: CPU count)')
    parser.add_argument('--methods', nargs='*', default=['RK45', 'DOP853'],
                        help='solve_ivp methods (default: RK45 DOP853; none to skip)')
    parser.add_argument('--quick', action='store_true',
                        help='smoke run: 2 periods, M up to 100, once')
    parser.add_argument('--out', default=os.path.join(ROOT, 'bench', 'results.json'))
    opts = parser.parse_args(argv)
    if opts.quick:
        opts.periods, opts.repeat = 2.0, 1
        opts.sizes = [m for m in opts.sizes if m <= 100] or [1]
    machine = machine_state()
    print(f"machine: {machine['cpu_count']} x {machine['cpu_model']}, load average "
          + ' '.join(f'{v:.2f}' for v in machine['load_average'])
          + f", Python {machine['python']}, numpy {machine['numpy']}, scipy {machine['scipy']}")
    results = {}
    for b in BENCHMARKS:
        if b.key not in opts.sections:
            continue
        print(f'\n## {b.title}', flush=True)
        start = {'timestamp': machine_state()['timestamp'],
                 'load_average_before': list(os.getloadavg())}
        results[b.key] = {**b.run(opts), **start, 'load_average_after': list(os.getloadavg())}
        print(b.table(results[b.key]), flush=True)
    write_results(opts.out, machine, results)
    print(f'\nwrote {opts.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
