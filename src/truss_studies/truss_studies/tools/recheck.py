"""scripts/recheck: recompute a recorded run's force commands with the controller core.

    recheck FILE.mcap [--params FILE] [--set NODE.PARAM=VALUE ...] [--tolerance TOL]
                      [--json OUT] [--namespace NS]

Feeds every recorded state that a recorded command answers (the command's ``step`` names the
state), in the order of the commands, through
:meth:`~fuzzy_fl_controller.core.controller.Controller.compute` (a force that is not finite
becomes the safe command, zero force, as in the node) and compares the recomputed forces with
the recorded ones. The controller is built from the run's own
parameters (MCAP metadata ``run_parameters``), or from ``--params`` when given, plus the
``--set`` overrides: so a log (from hardware, say) can be checked against a new tuning.

Lockstep: a repeated request is answered with the same command without a control step, so a
step that is commanded more than once is computed once (every copy is compared with it).
Realtime: every command is one control step (the timer may sample the same newest state
twice), so each is computed.

Prints the number of commands compared, max |Δu| and the first divergence above the
tolerance (step, tau, recorded, recomputed); exit code 0 within the tolerance, 1 beyond it,
2 when the file, the parameters or a control-law plugin cannot be used.
"""

import argparse
import json
import sys
from typing import List, Optional

from truss_studies.recheck import DEFAULT_TOLERANCE, format_report, recheck


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='recheck', description=__doc__.split('\n')[0])
    parser.add_argument('file', metavar='FILE.mcap', help='recorded run')
    parser.add_argument('--params', metavar='FILE',
                        help="ROS 2 parameter YAML (default: the run's own parameters from "
                             "the metadata record 'run_parameters')")
    parser.add_argument('--set', metavar='NODE.PARAM=VALUE', action='append', default=[],
                        dest='overrides', help='override one parameter (repeatable)')
    parser.add_argument('--tolerance', type=float, default=DEFAULT_TOLERANCE,
                        help=f'largest |du| still counted as equal (default '
                             f'{DEFAULT_TOLERANCE:g})')
    parser.add_argument('--json', metavar='OUT', help='also write the report as JSON')
    parser.add_argument('--namespace', metavar='NS', help='the plant-controller pair in '
                        'namespace NS (topics NS/truss/...; default: /truss/...)')
    args = parser.parse_args(argv)
    try:
        report = recheck(args.file, args.params, args.overrides, args.tolerance,
                         args.namespace)
    except ValueError as exc:   # RecheckError, Parameter(File)Error, PluginError
        print(f'recheck: error: {exc}', file=sys.stderr)
        return 2
    if report['warning']:
        print(f"recheck: warning: {report['warning']}", file=sys.stderr)
    print(format_report(report))
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as f:
            json.dump(report, f, indent=2)
            f.write('\n')
    return 0 if report['within_tolerance'] else 1


if __name__ == '__main__':
    sys.exit(main())
