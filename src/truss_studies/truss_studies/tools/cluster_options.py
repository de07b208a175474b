"""The command-line options of where a sweep runs, for ``sweep`` and ``compare_laws``.

``--workers`` or ``--scheduler`` (default $DASK_SCHEDULER_ADDRESS), ``--connect-timeout``,
``--batch-size``, ``--resume``, ``--out``, ``--quiet``: the fields of
:class:`truss_studies.sweep.SweepSetup`.
"""

import argparse
import os

from truss_studies.sweep import SweepSetup


def add_cluster_arguments(parser: argparse.ArgumentParser, batch_help: str) -> None:
    """Add the options of :class:`SweepSetup` but the parameter ones to ``parser``."""
    where = parser.add_mutually_exclusive_group()
    where.add_argument('--workers', type=int, default=None,
                       help='worker processes of the LocalCluster on 127.0.0.1 (default: '
                       'the number of CPUs)')
    where.add_argument('--scheduler', metavar='ADDRESS', default=None,
                       help='run on the Dask cluster of this scheduler, e.g. '
                       'tcp://10.0.0.5:8786 (default: $DASK_SCHEDULER_ADDRESS, unless '
                       '--workers is given)')
    parser.add_argument('--connect-timeout', type=float, default=SweepSetup.connect_timeout,
                        metavar='S', help='seconds the --scheduler gets to answer '
                        f'(default: {SweepSetup.connect_timeout:g})')
    parser.add_argument('--batch-size', type=int, default=None, metavar='B', help=batch_help)
    parser.add_argument('--resume', action='store_true',
                        help='keep the batch files in DIR/batches and compute only the missing')
    parser.add_argument('--out', required=True, metavar='DIR', help='output directory')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')


def check_cluster_arguments(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Fill in the scheduler or the workers; ``parser.error`` (exit 2) for a bad value."""
    if args.scheduler is None and args.workers is None:
        args.scheduler = os.environ.get('DASK_SCHEDULER_ADDRESS') or None
    if args.scheduler is None:
        if args.workers is None:
            args.workers = os.cpu_count() or 1
        if args.workers < 1:
            parser.error('--workers must be >= 1')
    if args.batch_size is not None and args.batch_size < 1:
        parser.error('--batch-size must be >= 1')
