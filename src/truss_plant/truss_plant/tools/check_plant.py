"""scripts/check_plant: conformance check of the plant side of the controller/plant contract.

    check_plant [--params FILE] [--set NODE.PARAM=VALUE ...] [--duration S]
                [--mode auto|lockstep|realtime] [--timeout S] [--max-jitter-us US]
                [--json FILE] [--namespace NS] [--ros-args -r __ns:=NS ...]

Checks whatever node publishes the state topic of the namespace (``/truss/state`` by
default) right now against the topic contract, clause by clause
(:mod:`truss_plant.check_plant`), standing in for the controller: NO CONTROLLER MAY RUN AT
THE SAME TIME. The timing is read from the plant's parameter file.

Exit status: 0 if every clause passes, 1 if any fails, 2 on bad usage (bad options or
parameter file, or a controller running), 130 when interrupted.
"""

import argparse
import math
import sys
from typing import List, Optional

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.utilities import remove_ros_args

from truss_plant.check_plant import FORCES, check_and_report
from truss_runtime import param_files

RCLError = _rclpy.RCLError
PAPER_YAML = param_files.packaged_parameter_file('truss_plant')   # installed config/paper.yaml


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"'{text}' must be a positive finite number")
    return value


def _namespace(text: str) -> str:
    if not text.strip('/'):
        raise argparse.ArgumentTypeError(f"'{text}' is not a namespace (e.g. /rig_a)")
    return '/' + text.strip('/')


def parse_args(argv: List[str]) -> argparse.Namespace:
    """Command line (ROS arguments excluded); argparse exits 2 on bad usage."""
    parser = argparse.ArgumentParser(
        prog='check_plant', description='Conformance check of the plant side of the '
        'controller/plant contract, against the plant running now.',
        epilog='The check stands in for the controller: no controller may run at the same '
        'time. Start the plant (simulated or hardware driver) first; in lockstep it must '
        'accept the check as its state subscriber and command publisher. The check commands '
        f'{FORCES[0]:g} for the first half of the window and {FORCES[1]:g} for the second '
        '(realtime: 0 when it ends). ROS arguments (--ros-args -r __ns:=/rig_a) are those of '
        'the check\'s node, as for any ROS node. Exit status: 0 all clauses pass, 1 a clause '
        'fails, 2 bad usage (bad options or parameter file, a controller running).')
    parser.add_argument('--params', metavar='FILE', default=PAPER_YAML,
                        help="the plant's ROS 2 parameter file (default: config/paper.yaml)")
    parser.add_argument('--set', metavar='NODE.PARAM=VALUE', action='append', default=[],
                        dest='overrides', help='override one parameter (repeatable), e.g. '
                        "'/**.seconds_per_tau=0.3'")
    parser.add_argument('--duration', type=_positive, default=5.0, metavar='S',
                        help='observation window in seconds (default 5)')
    parser.add_argument('--mode', choices=('auto', 'lockstep', 'realtime'), default='auto',
                        help='auto (default): lockstep if a received state has '
                        'command_requested; every clause uses the mode so decided')
    parser.add_argument('--timeout', type=_positive, default=10.0, metavar='S',
                        help='seconds to wait for a plant and its first states (default 10)')
    parser.add_argument('--max-jitter-us', type=_positive, default=None, metavar='US',
                        help='realtime: bound on p99 |inter-arrival - period| (default: half '
                        'a period)')
    parser.add_argument('--json', metavar='FILE', help='also write the report as JSON')
    parser.add_argument('--namespace', type=_namespace, metavar='NS',
                        help='check the plant in namespace NS (e.g. /rig_a); the same as '
                        '--ros-args -r __ns:=NS')
    return parser.parse_args(argv)


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point: 0 all clauses pass, 1 any fails, 2 bad usage, 130 interrupted."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        own_args = remove_ros_args(['check_plant', *argv])[1:]
    except RCLError as exc:
        print(f'check_plant: error: bad ROS arguments: {exc}', file=sys.stderr)
        return 2
    try:
        args = parse_args(own_args)
    except SystemExit as exc:
        return int(exc.code or 0)
    ros_args = argv if '--ros-args' in argv else []
    if args.namespace is not None:
        if any(arg.startswith('__ns:=') for arg in ros_args):
            print('check_plant: error: give the namespace once: --namespace or '
                  '--ros-args -r __ns:=NS', file=sys.stderr)
            return 2
        ros_args = ros_args + ['--ros-args', '-r', f'__ns:={args.namespace}']
    return check_and_report(args.params, args.overrides, args.mode, args.duration,
                            args.timeout, args.max_jitter_us, args.json, ros_args)


if __name__ == '__main__':
    sys.exit(main())
