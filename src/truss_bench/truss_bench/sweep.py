"""Section 6, sweeps on Dask: a LocalCluster against one process and a plain process pool.

``scripts/sweep montecarlo`` of ``scenarios`` (10,000) paper-case runs on the default
LocalCluster (one worker per CPU), wall time from the call to its files (cluster start and
JIT cache load included), against the same runs in one process and on a plain process pool
of as many processes: ratio_dask_to_best_in_process (throughput: the sweep's runs from its
first task to its last result against the peers' runs, none counting its process start or
JIT load; ``ratio_all_in`` beside it counts the sweep's whole call) and seconds_10k_40 (the
whole call, scaled to 10,000 runs x 40 periods).
"""

import concurrent.futures as cf
from dataclasses import dataclass
import json
import os
import tempfile
import time

import numpy as np

from fuzzy_fl_controller.core import batch
from truss_bench.common import PAPER_YAML, paper_case

KEY = 'sweep'
TITLE = '6. Sweeps on Dask: LocalCluster against one process and a pool'


@dataclass(frozen=True)
class Options:
    """What section 6 runs: paper-case scenarios per engine, forcing periods per run."""

    scenarios: int = 10000
    periods: float = 40.0


def _pool_peer(plants, ctls, periods: float, jobs: int) -> float:
    """Return the seconds of a plain process pool over equal chunks (a peer only)."""
    edges = np.linspace(0, len(plants), jobs + 1).round().astype(int)
    parts = [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]
    with cf.ProcessPoolExecutor(max_workers=jobs) as pool:
        one = slice(0, 1)
        list(pool.map(batch.simulate_batch, [plants.take(one)] * jobs, [ctls.take(one)] * jobs,
                      [0.01] * jobs))                                      # start + JIT load
        t0 = time.perf_counter()
        list(pool.map(_theorem_run, [plants.take(p) for p in parts],
                      [ctls.take(p) for p in parts], [periods] * jobs))
        return time.perf_counter() - t0


def _theorem_run(plants, ctls, periods: float):
    """Run what a Monte Carlo task computes: the closed loop with the theorem numbers."""
    return batch.simulate_batch(plants, ctls, periods, theorem=True)


def run(opts: Options) -> dict:
    """Time scripts/sweep montecarlo on the default LocalCluster against two peers.

    Mode fuzzy, no spread: the paper case ``scenarios`` times; wall time from the command's
    start to its files, against the same runs (with the theorem numbers, as a Monte Carlo
    task computes them) in one process and on a process pool of as many workers.
    """
    from truss_studies.tools import sweep
    plant, cfg = paper_case('fuzzy')
    m, periods = opts.scenarios, opts.periods
    workers = os.cpu_count() or 1
    plants = batch.PlantBatch.from_config(plant, size=m)
    ctls = batch.ControllerBatch.from_config(cfg, size=m)
    batch.simulate_batch(plants.take(slice(0, 1)), ctls.take(slice(0, 1)), 0.01)  # JIT
    t0 = time.perf_counter()
    _theorem_run(plants, ctls, periods)
    in_process = time.perf_counter() - t0
    pool = _pool_peer(plants, ctls, periods, workers)
    with tempfile.TemporaryDirectory(prefix='truss_sweep_bench_') as out:
        t0 = time.perf_counter()
        code = sweep.main(['montecarlo', '--params', PAPER_YAML, '--set',
                           'fuzzy_fl_controller.mode=fuzzy', '--modes', 'fuzzy',
                           '--spread', '0', '--scenarios', str(m), '--periods', f'{periods:g}',
                           '--workers', str(workers), '--batch-size', '1000',
                           '--quiet', '--out', out])
        dask_seconds = time.perf_counter() - t0
        if code != 0:
            raise RuntimeError(f'sweep montecarlo exited with {code}')
        with open(os.path.join(out, 'run.json'), encoding='utf-8') as f:
            compute = json.load(f)['compute_seconds']
    best = min(in_process, pool)
    return {'case': f'{m} paper-case runs (mode fuzzy) of {periods:g} periods',
            'scenarios': m, 'periods': periods, 'workers': workers,
            'in_process': {'seconds': in_process, 'runs_per_second': m / in_process},
            'pool': {'seconds': pool, 'runs_per_second': m / pool},
            'dask': {'seconds': dask_seconds, 'runs_per_second': m / dask_seconds,
                     'compute_seconds': compute},
            'ratio_dask_to_best_in_process': best / compute,
            'ratio_all_in': best / dask_seconds,
            'seconds_10k_40': dask_seconds * (10000 / m) * (40 / periods)}


def table(r: dict) -> str:
    """Return the seconds and runs/s of the three engines and the throughput ratios."""
    lines = [f"case: {r['case']}", '| engine | seconds | runs/s |', '|---|---|---|']
    for name, key in (('batch engine, 1 process', 'in_process'),
                      (f"process pool peer, {r['workers']} processes", 'pool'),
                      (f"sweep on a Dask LocalCluster of {r['workers']} workers (all in)",
                       'dask')):
        lines.append(f"| {name} | {r[key]['seconds']:.3g} | {r[key]['runs_per_second']:.4g} |")
    lines.append(f"throughput ratio Dask / best in-process: "
                 f"{r['ratio_dask_to_best_in_process']:.3f} (target >= 0.95; the runs alone: "
                 f"the sweep's first task to its last result against the peers' runs, each "
                 f"without its process start and JIT load); all in: {r['ratio_all_in']:.3f} "
                 f"(the sweep's {r['dask']['seconds'] - r['dask']['compute_seconds']:.1f} s "
                 f"outside the runs: cluster start, kernel load, CSV, plots); "
                 f"seconds_10k_40 = {r['seconds_10k_40']:.1f}, all in (target < 25)")
    return '\n'.join(lines)
