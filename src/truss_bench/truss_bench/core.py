"""Section 4, the core alone: paper runs per second, and the engine beside compiled peers.

Paper runs per second (config/paper.yaml, mode fuzzy, ``periods`` forcing periods) of the
scalar core (closed_loop.simulate); of the batch engine (the numba kernel, JIT warm-up
measured apart: cold and from the cache) at M = ``sizes`` scenarios per call, each beside
the fair C peer on the same scenarios (:mod:`truss_bench.compiled_peer`: the kernel's work
in C, one core; every scenario checked bit for bit); the peer's earlier build and the
structure-of-arrays floor; and scipy.integrate.solve_ivp closed loops (the force held over
each control interval, so integrated interval by interval) at the tolerance that matches the
RK4's trajectory error.
"""

from dataclasses import dataclass
import math
import os
import subprocess
import sys
import tempfile
import time
from typing import Tuple

import numpy as np

from fuzzy_fl_controller.core import batch
from fuzzy_fl_controller.core.closed_loop import check_compatible, simulate
from fuzzy_fl_controller.core.controller import Controller
from truss_bench.common import best_of, paper_case
from truss_plant.core.model import PlantConfig, equation_of_motion, excitation

KEY = 'core'
TITLE = '4. The core alone: paper runs per second'


@dataclass(frozen=True)
class Options:
    """What section 4 measures: run length, batch sizes, repetitions, solve_ivp methods."""

    periods: float = 40.0
    sizes: Tuple[int, ...] = (1, 10, 100, 1000, 10000, 100000)
    repeat: int = 3             # best of
    methods: Tuple[str, ...] = ('RK45', 'DOP853')


def ivp_closed_loop(plant: PlantConfig, controller: Controller,
                    periods: float, method: str, rtol: float, atol: float):
    """Simulate the sampled closed loop with scipy.integrate.solve_ivp as the plant integrator.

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

    def rhs(t, y, u):
        """(x', x'') with the model's one right-hand side (model.equation_of_motion)."""
        return y[1], equation_of_motion(excitation(t, p), y[0], y[1], u, p)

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


def ivp_section(opts: Options, plant: PlantConfig, cfg) -> dict:
    """solve_ivp at matched accuracy: loosest decade tolerance with error <= the RK4's."""
    ref_method, ref_tol = 'DOP853', 1e-13
    t0 = time.perf_counter()
    ref = ivp_closed_loop(plant, Controller(cfg), opts.periods, ref_method,
                          ref_tol, ref_tol * 1e-2)
    ref_seconds = time.perf_counter() - t0

    def error(x, v):
        return float(max(np.max(np.abs(x - ref[0])), np.max(np.abs(v - ref[1]))))

    rk4 = simulate(plant, Controller(cfg), opts.periods)
    rk4_error = error(rk4.x, rk4.x_dot)
    fine_plant = PlantConfig(plant.truss, plant.initial_state, 8 * plant.plant_rate_factor)
    fine = simulate(fine_plant, Controller(cfg), opts.periods)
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
            x, v, _, nfev = ivp_closed_loop(plant, Controller(cfg),
                                            opts.periods, method, tol, tol)
            seconds = time.perf_counter() - t0
            tried.append({'tol': tol, 'error': error(x, v), 'seconds': seconds, 'nfev': nfev})
            if tried[-1]['error'] <= rk4_error:
                break
        match = tried[-1]
        seconds = min(match['seconds'], best_of(opts.repeat - 1, lambda: ivp_closed_loop(
            plant, Controller(cfg), opts.periods, method, match['tol'],
            match['tol']))) if opts.repeat > 1 else match['seconds']
        out['methods'][method] = {'rtol': match['tol'], 'atol': match['tol'],
                                  'error': match['error'], 'matched': match['error'] <= rk4_error,
                                  'nfev': match['nfev'], 'seconds_per_run': seconds,
                                  'runs_per_second': 1.0 / seconds, 'tried': tried}
    return out


def jit_warmup() -> dict:
    """Return the seconds of a new process's first simulate_batch call: cold, then cached."""
    code = ('import time; t = time.perf_counter(); from fuzzy_fl_controller.core import batch; '
            'from truss_plant.core.model import PlantConfig; '
            'from fuzzy_fl_controller.core.controller import ControllerConfig; '
            'p = batch.PlantBatch.from_config(PlantConfig.from_dict({}), size=1); '
            'c = batch.ControllerBatch.from_config(ControllerConfig.from_dict({}), size=1); '
            'batch.simulate_batch(p, c, 0.01); print(time.perf_counter() - t)')
    with tempfile.TemporaryDirectory(prefix='truss_numba_') as cache:
        env = dict(os.environ, TRUSS_NUMBA_CACHE=cache)
        times = [float(subprocess.run([sys.executable, '-c', code], env=env, check=True,
                                      capture_output=True, text=True).stdout)
                 for _ in range(2)]
    return {'cold_seconds': times[0], 'cached_seconds': times[1]}


def _engine_and_peer(plant, cfg, periods: float, m: int, repeat: int, peer):
    """Time the batch engine and the fair C peer on the same M drawn scenarios.

    Both: the best of ``repeat`` whole calls (tables included); the disagreements of every
    scenario between the two (:func:`compiled_peer.disagreements`). Returns the row, the
    engine's outputs (:func:`compiled_peer.engine_outputs`) and the scenarios drawn.
    """
    from truss_bench import compiled_peer
    steps = plant.steps_for_periods(periods)
    drawn = compiled_peer.draw(plant, m)
    plants = batch.PlantBatch.from_config(plant, **drawn)
    ctls = batch.ControllerBatch.from_config(cfg, size=m)
    best, result = math.inf, None
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        result = batch.simulate_batch(plants, ctls, periods)
        best = min(best, time.perf_counter() - t0)
    engine = compiled_peer.engine_outputs(result, plant, periods)
    row = {'M': m, 'seconds': best, 'runs_per_second': m / best,
           'ns_per_scenario_step': best / (m * steps) * 1e9}
    if peer is not None:
        runs = [peer.run(plant, cfg, periods, drawn) for _ in range(max(1, repeat))]
        ns = min(r['ns_per_scenario_step'] for r in runs)
        row.update(peer_ns_per_scenario_step=ns,
                   engine_over_peer=row['ns_per_scenario_step'] / ns,
                   disagreements=compiled_peer.disagreements(engine, runs[0]['outputs'],
                                                             steps))
    return row, engine, drawn


def _extra_builds(plant, cfg, periods: float, drawn, engine, repeat: int) -> list:
    """Return the earlier build of the peer and the floor on ``drawn``, with their checks."""
    from truss_bench import compiled_peer
    rows = []
    for name, flags, floor in (('peer, the earlier build', compiled_peer.UNFAIR_FLAGS, False),
                               ('structure-of-arrays floor', compiled_peer.FAIR_FLAGS, True)):
        with compiled_peer.built(flags, floor) as peer:
            runs = [peer.run(plant, cfg, periods, drawn) for _ in range(max(1, repeat))]
            rows.append({'name': name, 'flags': peer.flags, 'M': len(drawn['gamma']),
                         'ns_per_scenario_step': min(r['ns_per_scenario_step'] for r in runs),
                         'disagreements': compiled_peer.disagreements(
                             engine, runs[0]['outputs'], plant.steps_for_periods(periods))})
    return rows


def run(opts: Options) -> dict:
    """Measure the scalar core, the engine beside the fair C peer, the extra builds, solve_ivp.

    The engine and the fair peer at M = ``sizes`` on the same drawn scenarios; the earlier
    (unfair) peer build and the floor at the largest M up to 10,000 (else the smallest).
    """
    from truss_bench import compiled_peer
    plant, cfg = paper_case('fuzzy')
    steps = plant.steps_for_periods(opts.periods)
    result = {'case': f'config/paper.yaml, mode fuzzy, {opts.periods:g} forcing periods '
                      f'({steps} RK4 steps, {steps // 5} control samples), gamma, alpha2, '
                      'alpha3 drawn per scenario (+-20 %, as the Monte Carlo study)',
              'periods': opts.periods, 'steps_per_run': steps, 'repeat': opts.repeat,
              'timing': 'best of repeat whole calls, tables included: the engine\'s '
                        'simulate_batch from Python (1024 scenarios per kernel call), the '
                        'peers\' sin table, arrays and loops over blocks of 1024 scenarios '
                        '(no process start, no file I/O); one core each'}
    seconds = best_of(opts.repeat, lambda: simulate(plant, Controller(cfg),
                                                    opts.periods))
    result['scalar'] = {'seconds_per_run': seconds, 'runs_per_second': 1.0 / seconds}
    batch.simulate_batch(batch.PlantBatch.from_config(plant, size=1),     # JIT warm-up,
                         batch.ControllerBatch.from_config(cfg, size=1), 0.01)  # see 'jit'
    m_extra = max((m for m in opts.sizes if m <= 10000), default=min(opts.sizes))
    try:
        with compiled_peer.built(compiled_peer.FAIR_FLAGS) as peer:
            result['peer'] = {'compiler': peer.compiler, 'flags': peer.flags}
            rows = [_engine_and_peer(plant, cfg, opts.periods, m, opts.repeat, peer)
                    for m in opts.sizes]
    except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
        result['peer'] = {'error': f'not run: {exc}'}
        rows = [_engine_and_peer(plant, cfg, opts.periods, m, opts.repeat, None)
                for m in opts.sizes]
    result['batch'] = [row for row, _, _ in rows]
    if 'error' not in result['peer']:
        _, engine, drawn = rows[list(opts.sizes).index(m_extra)]
        try:
            result['extra_builds'] = _extra_builds(plant, cfg, opts.periods, drawn, engine,
                                                   opts.repeat)
        except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
            result['extra_builds_error'] = f'not run: {exc}'
    del rows
    result['jit'] = jit_warmup()
    if opts.methods:
        result['solve_ivp'] = ivp_section(opts, plant, cfg)
    return result


def table(r: dict) -> str:
    """Return the runs/s table of section 4 and the note on the solve_ivp tolerances."""
    lines = [f"case: {r['case']}",
             '| engine | scenarios per call | s per call | runs/s | ns per scenario-step |',
             '|---|---|---|---|---|']
    steps = r['steps_per_run']

    def row(name, m, seconds):
        lines.append(f'| {name} | {m} | {seconds:.3g} | {m / seconds:.4g} | '
                     f'{seconds / (m * steps) * 1e9:.3g} |')

    row('scalar core (closed_loop.simulate)', 1, r['scalar']['seconds_per_run'])
    peer = r.get('peer', {})
    lines += ['', f"batch engine (numba kernel, 1 process) beside the fair C peer "
                  f"({' '.join(peer.get('flags', []))}, 1 core); {r.get('timing', '')}",
              '| M | engine s per call | engine ns per scenario-step | peer ns | engine / peer '
              '| scenario values differing from the engine (bit for bit) |',
              '|---|---|---|---|---|---|']
    for b in r['batch']:
        differ = b.get('disagreements')
        lines.append(f"| {b['M']} | {b['seconds']:.3g} | {b['ns_per_scenario_step']:.3g} | "
                     + (f"{b['peer_ns_per_scenario_step']:.3g} | {b['engine_over_peer']:.2f} "
                        f"| {sum(differ.values())} |" if differ is not None else '- | - | - |'))
    for x in r.get('extra_builds', []):
        lines.append(f"{x['name']} ({' '.join(x['flags'])}) at M = {x['M']}: "
                     f"{x['ns_per_scenario_step']:.3g} ns per scenario-step, "
                     f"{sum(x['disagreements'].values())} scenario values differing from the "
                     "engine" + (' (fused multiply-adds round differently)'
                                 if '-ffp-contract=off' not in x['flags'] else ''))
    if 'error' in peer:
        lines.append(f"C peer: {peer['error']}")
    if 'extra_builds_error' in r:
        lines.append(f"the extra builds: {r['extra_builds_error']}")
    jit = r.get('jit')
    if jit:
        lines.append(f"JIT warm-up (first call in a new process, counted in no row above): "
                     f"{jit['cold_seconds']:.1f} s compiling, {jit['cached_seconds']:.1f} s "
                     f"with the on-disk cache (numba import included)")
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
