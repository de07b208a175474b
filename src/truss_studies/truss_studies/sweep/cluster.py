"""A sweep's batches on Dask.

The cluster (:class:`Cluster`), the batches (:func:`batches`, :func:`run_batches`: each
result written to DIR/batches/ as it arrives, a resumed sweep computing only the missing
ones), a whole sweep's run on its cluster (:func:`run_on_dask`) and its record DIR/run.json
(:func:`write_run`).
"""

import hashlib
import json
import math
import os
import pickle
import resource
import sys
import time
from typing import Callable, List, NamedTuple, Optional, Sequence

import numpy as np

from fuzzy_fl_controller.core import batch
from truss_studies.sweep.options import SweepSetup


class SchedulerUnreachable(RuntimeError):
    """The Dask scheduler at the given address did not answer."""


class Cluster:
    """A Dask client: on a LocalCluster (127.0.0.1) or on the scheduler at ``address``.

    LocalCluster: ``workers`` processes of one thread each (the engine is single-threaded
    numba code; one process per core), each with memory_limit = system memory / workers.
    Every worker compiles or loads the batch kernel before the first task.
    SchedulerUnreachable when the scheduler does not answer within ``connect_timeout``.
    """

    def __init__(self, workers: Optional[int] = None, address: Optional[str] = None,
                 connect_timeout: str = '10s'):
        from distributed import Client, LocalCluster
        self.cluster = None
        self.address = address
        if address:
            try:
                self.client = Client(address, timeout=connect_timeout)
            except (OSError, TimeoutError) as exc:
                raise SchedulerUnreachable(
                    f'cannot reach the Dask scheduler at {address} '
                    f'(within {connect_timeout}): {exc}') from None
        else:
            self.cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1,
                                        threads_per_worker=1, processes=True,
                                        host='127.0.0.1', dashboard_address='127.0.0.1:0',
                                        memory_limit='auto')
            self.client = Client(self.cluster)
        self.client.run(batch.load_kernel)

    @property
    def dashboard(self) -> Optional[str]:
        """The dashboard's address, if the scheduler serves one."""
        try:
            return self.client.dashboard_link
        except Exception:          # no dashboard (dask scheduler --no-dashboard)
            return None

    def describe(self) -> str:
        """Return one line: the scheduler, the number of workers and the dashboard."""
        workers = self.client.scheduler_info().get('workers', {})
        where = self.address or f'LocalCluster {self.client.scheduler.address}'
        return (f'dask: {where}, {len(workers)} workers'
                + (f', dashboard {self.dashboard}' if self.dashboard else ''))

    def close(self) -> None:
        """Close the client, and the LocalCluster if this object started one."""
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def __enter__(self) -> 'Cluster':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_cluster(setup: SweepSetup) -> Cluster:
    """Open the cluster ``setup`` names; describe it on stderr unless ``setup.quiet``."""
    cluster = Cluster(setup.workers, setup.scheduler, f'{setup.connect_timeout:g}s')
    if not setup.quiet:
        print(cluster.describe(), file=sys.stderr, flush=True)
    return cluster


def batches(total: int, size: int, unit: int = 1) -> List[slice]:
    """Return slices covering range(total), ``size`` each (rounded up to a multiple of unit)."""
    size = max(unit, unit * math.ceil(size / unit))
    return [slice(a, min(a + size, total)) for a in range(0, total, size)]


def _batch_path(out: str, name: str, part: slice) -> str:
    return os.path.join(out, 'batches', f'{name}-{part.start:09d}-{part.stop:09d}.npy')


def _save_atomic(path: str, array: np.ndarray) -> None:
    tmp = path + '.part'
    with open(tmp, 'wb') as f:
        np.save(f, array, allow_pickle=False)
    os.replace(tmp, path)


class BatchRun(NamedTuple):
    """The batch files of a sweep and how long computing them took.

    ``paths``: one .npy file per part, in the order of the parts. ``compute_seconds``: from
    the first task submitted to the last result saved (None when every batch was on disk
    already). ``wall_seconds`` (:func:`run_on_dask` only; else None): the whole run, the
    cluster's start and close included.
    """

    paths: List[str]
    compute_seconds: Optional[float]
    wall_seconds: Optional[float] = None


def run_batches(cluster: Cluster, func: Callable, args: tuple, parts: Sequence[slice],
                out: str, name: str, resume: bool, show: bool, unit: str) -> BatchRun:
    """Run ``func(*args, part) -> array`` for every part on the cluster, saving each result.

    Each result is saved to DIR/batches/ as it arrives.

    With ``resume``, parts whose file exists are not computed again (DIR/batches/NAME.sweep,
    a hash of ``func``'s name and ``args``, must match: batches of a sweep with other
    parameters raise ValueError). A tqdm bar on stderr (``show``) counts the items of the
    finished batches in ``unit``; a lost worker's batches are rescheduled by Dask.
    """
    from distributed import as_completed
    from tqdm import tqdm
    os.makedirs(os.path.join(out, 'batches'), exist_ok=True)
    paths = [_batch_path(out, name, p) for p in parts]
    stamp = os.path.join(out, 'batches', f'{name}.sweep')
    fingerprint = hashlib.sha256(pickle.dumps((func.__name__, args), protocol=4)).hexdigest()
    if resume and os.path.exists(stamp):
        with open(stamp, encoding='utf-8') as f:
            if f.read().strip() != fingerprint:
                raise ValueError(f'--resume: {out}/batches holds the batches of another '
                                 f'{name} sweep (other parameters); use a new --out')
    if not resume:
        for path in paths:
            if os.path.exists(path):
                os.remove(path)
    with open(stamp, 'w', encoding='utf-8') as f:
        f.write(fingerprint + '\n')
    todo = [(p, path) for p, path in zip(parts, paths) if not os.path.exists(path)]
    total = sum(p.stop - p.start for p in parts)
    done = total - sum(p.stop - p.start for p, _ in todo)
    with tqdm(total=total, initial=done, desc=name, unit=unit, file=sys.stderr,
              disable=not show, dynamic_ncols=True) as bar:
        if not todo:
            return BatchRun(paths, None)
        t0 = time.perf_counter()
        futures = {cluster.client.submit(func, *args, p, key=f'{name}-{p.start}-{p.stop}',
                                         pure=False): (p, path) for p, path in todo}
        for future in as_completed(futures):
            part, path = futures.pop(future)
            _save_atomic(path, future.result())
            future.release()
            bar.update(part.stop - part.start)
    return BatchRun(paths, time.perf_counter() - t0)


def run_on_dask(setup: SweepSetup, name: str, func: Callable, args: tuple,
                parts: Sequence[slice], unit: str) -> BatchRun:
    """Run :func:`run_batches` on the cluster of ``setup`` (opened, then closed).

    The batch files go to ``setup.out``; ``wall_seconds`` counts the cluster's start and
    close too.
    """
    t0 = time.perf_counter()
    with open_cluster(setup) as cluster:
        done = run_batches(cluster, func, args, parts, setup.out, name, setup.resume,
                           not setup.quiet, unit)
    return done._replace(wall_seconds=time.perf_counter() - t0)


def write_run(setup: SweepSetup, command: str, timing: BatchRun, items: int,
              extra: Optional[dict] = None) -> dict:
    """Write DIR/run.json, how this run went, and return it.

    Wall and compute seconds, items per wall second, the cluster, the batch size and the
    client's peak memory in MiB, and the entries of ``extra`` (a sweep's phases): no
    results.
    """
    run = {'command': command, 'wall_seconds': timing.wall_seconds,
           'items_per_second': items / timing.wall_seconds,
           'compute_seconds': timing.compute_seconds,
           'workers': setup.workers, 'scheduler': setup.scheduler,
           'batch_size': setup.batch_size, 'resume': setup.resume,
           'client_max_rss_mib': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    run.update(extra or {})
    os.makedirs(setup.out, exist_ok=True)
    with open(os.path.join(setup.out, 'run.json'), 'w', encoding='utf-8') as f:
        json.dump(run, f, indent=2)
        f.write('\n')
    return run
