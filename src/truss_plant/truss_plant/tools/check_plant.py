"""scripts/check_plant: conformance check of the plant side of the controller/plant contract.

    check_plant [--params FILE] [--set NODE.PARAM=VALUE ...] [--duration S]
                [--mode auto|lockstep|realtime] [--timeout S] [--max-jitter-us US]
                [--json FILE]

Checks whatever node publishes ``/truss/state`` right now against the topic contract, clause
by clause (:mod:`truss_plant.check_plant`), standing in for the controller: NO
CONTROLLER MAY RUN AT THE SAME TIME. The timing is read from the plant's parameter file.

Exit status: 0 if every clause passes, 1 if any fails, 2 on bad usage (bad options or
parameter file, or a controller running), 130 when interrupted.
"""

import argparse
import json
import math
import signal
import sys
from typing import List, Optional

from truss_runtime import param_files
from truss_plant.check_plant import (FORCES, UsageError, format_report, json_report,
                                             load_timing, run_check)

PAPER_YAML = param_files.packaged_parameter_file('truss_plant')   # installed config/paper.yaml


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"'{text}' must be a positive finite number")
    return value


def parse_args(argv: Optional[List[str]]) -> argparse.Namespace:
    """Command line; argparse exits 2 on bad usage."""
    parser = argparse.ArgumentParser(
        prog='check_plant', description='Conformance check of the plant side of the '
        'controller/plant contract, against the plant running now.',
        epilog='The check stands in for the controller: no controller may run at the same '
        'time. Start the plant (simulated or hardware driver) first; in lockstep it must '
        'accept the check as its state subscriber and command publisher. The check commands '
        f'{FORCES[0]:g} for the first half of the window and {FORCES[1]:g} for the second '
        '(realtime: 0 when it ends). Exit status: 0 all clauses pass, 1 a clause fails, 2 bad '
        'usage (bad options or parameter file, a controller running).')
    parser.add_argument('--params', metavar='FILE', default=PAPER_YAML,
                        help="the plant's ROS 2 parameter file (default: config/paper.yaml)")
    parser.add_argument('--set', metavar='NODE.PARAM=VALUE', action='append', default=[],
                        dest='overrides', help='override one parameter (repeatable), e.g. '
                        "'/**.seconds_per_tau=0.3'")
    parser.add_argument('--duration', type=_positive, default=5.0, metavar='S',
                        help='observation window in seconds (default 5)')
    parser.add_argument('--mode', choices=('auto', 'lockstep', 'realtime'), default='auto',
                        help='auto (default): lockstep if a received state has '
                        'command_requested')
    parser.add_argument('--timeout', type=_positive, default=10.0, metavar='S',
                        help='seconds to wait for a plant and its first states (default 10)')
    parser.add_argument('--max-jitter-us', type=_positive, default=None, metavar='US',
                        help='realtime: bound on p99 |inter-arrival - period| (default: half '
                        'a period)')
    parser.add_argument('--json', metavar='FILE', help='also write the report as JSON')
    return parser.parse_args(argv)


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point: 0 all clauses pass, 1 any fails, 2 bad usage."""
    try:
        args = parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        timing = load_timing(args.params, args.overrides)
    except ValueError as exc:  # ParameterError and ParameterFileError are ValueErrors
        print(f'check_plant: error: {exc}', file=sys.stderr)
        return 2
    previous = signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        obs, clauses = run_check(timing, args.mode, args.duration, args.timeout,
                                 args.max_jitter_us)
    except UsageError as exc:
        print(f'check_plant: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('check_plant: interrupted', file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(format_report(obs, timing, clauses))
    if args.json:
        try:
            with open(args.json, 'w', encoding='utf-8') as f:
                json.dump(json_report(obs, timing, clauses), f, indent=2)
                f.write('\n')
        except OSError as exc:
            print(f'check_plant: error: cannot write {args.json}: {exc.strerror}',
                  file=sys.stderr)
            return 2
    return 0 if all(c.passed for c in clauses) else 1


if __name__ == '__main__':
    sys.exit(main())
