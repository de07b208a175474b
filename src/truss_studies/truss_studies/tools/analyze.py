"""scripts/analyze: metrics, figures and a Markdown index of recorded runs.

    analyze FILE.mcap ... --out DIR [--params FILE] [--namespace NS]

Writes DIR/<run>/metrics.json and the figures of every run, the paper's Figures 3 and 4 and
the tracking error across runs, and DIR/index.md (:mod:`truss_studies.analyze`);
prints the table of every run's metrics. ``--params`` gives the parameters of logs without
the metadata record 'run_parameters' (default: the built-in paper case). Exit 0, or 2 when a
file cannot be read or its parameters cannot be used.
"""

import argparse
import os
import sys
from typing import List, Optional

from truss_studies.analyze import load_runs, metrics_table, write_analysis


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='analyze', description=__doc__.split('\n')[0])
    parser.add_argument('files', nargs='+', metavar='FILE.mcap', help='recorded runs')
    parser.add_argument('--out', required=True, metavar='DIR', help='output directory')
    parser.add_argument('--params', metavar='FILE',
                        help="parameters for logs without 'run_parameters' metadata "
                             '(default: the built-in paper case)')
    parser.add_argument('--namespace', metavar='NS',
                        help='the plant-controller pair in namespace NS (topics NS/truss/...; '
                             'default: /truss/...)')
    args = parser.parse_args(argv)
    try:
        runs = load_runs(args.files, args.params, args.namespace)
        for run in runs:
            if run.warning:
                print(f'analyze: warning: {run.warning}', file=sys.stderr)
        write_analysis(runs, args.out)
    except ValueError as exc:   # unreadable run, bad parameters, a bad plugin
        print(f'analyze: error: {exc}', file=sys.stderr)
        return 2
    print(metrics_table(runs))
    print(f'wrote {os.path.join(args.out, "index.md")}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
