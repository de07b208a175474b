"""scripts/run_experiment: the closed loop over ROS 2, each node its own process.

    run_experiment --params FILE [--set NODE.PARAM=VALUE ...] --mode lockstep|realtime
                   --periods N --out DIR [--plant plant_node|driver_node] [--live [PORT]]
                   [--live-address ADDR] [--allow-remote] [--allow-parameter-writes]
                   [--namespace NS | --ros-args -r __ns:=NS]

What ``ros2 launch truss_bringup experiment.launch.py`` does on a full install, for machines
without ros2launch: both start the processes of one description
(:func:`truss_bringup.experiment.describe`). It writes the effective parameter file
DIR/parameters.yaml, starts the ``recorder_node`` (writing DIR/run.mcap), the
``controller_node`` and the ``plant_node`` with ``--ros-args --params-file``, lets the plant
simulate N forcing periods, then stops the others, and exits non-zero, naming the process
and, for a node that took its fault path, the reason, if any of them failed, or, in
lockstep, if a message is missing from the recording. DIR also gets trajectory.csv and
metrics.json computed from the recording (as scripts/simulate writes them), one log file
and one status file (``<name>.status.json``) per process.

``--plant driver_node`` runs the driver template with its simulated hardware adapter instead
of the exact plant (its parameters, e.g. ``--set truss_plant.sensor_noise=[0.001,0.002]``,
are validated too). ``--live`` also starts the ``live_bridge`` (port 8765, or PORT; 0: a
free one), so Foxglove watches the run (``ws://127.0.0.1:PORT``); the loop never waits for
it. Its clients read the controller's parameters; ``--allow-parameter-writes`` lets them set
them. ``--live-address`` binds another address; one other hosts can reach needs
``--allow-remote`` (docs/security.md). ``--namespace /rig_a`` (or ``--ros-args -r
__ns:=/rig_a``, as for any ROS node) runs every node of the run in that namespace.
"""

import argparse
import sys
from typing import List, Optional, Sequence, Tuple

from truss_bringup.experiment import DEFAULT_LIVE_PORT, PLANT_EXECUTABLES, TIME_MODES
from truss_bringup.run_experiment import run_experiment
from truss_runtime.param_files import add_parameter_arguments

PROGRAM = 'run_experiment'


def parser() -> argparse.ArgumentParser:
    """Return the parser of run_experiment's options (:func:`command` writes them)."""
    p = argparse.ArgumentParser(prog=PROGRAM, description=__doc__.split('\n')[0])
    add_parameter_arguments(p)
    p.add_argument('--mode', choices=TIME_MODES, default='lockstep',
                   help='time mode of the run (sets /**.time_mode)')
    p.add_argument('--periods', type=float, required=True,
                   help='forcing periods 2 pi/Omega to run')
    p.add_argument('--out', required=True, metavar='DIR', help='output directory')
    p.add_argument('--plant', choices=sorted(PLANT_EXECUTABLES), default='plant_node',
                   help='plant-side executable of truss_plant (default: plant_node; '
                   'driver_node: the driver template with simulated hardware)')
    p.add_argument('--live', nargs='?', type=int, const=DEFAULT_LIVE_PORT, metavar='PORT',
                   help=f'also start the live_bridge for Foxglove on PORT (default '
                   f'{DEFAULT_LIVE_PORT}; 0: a free port)')
    p.add_argument('--live-address', metavar='ADDR',
                   help='address the live_bridge binds (default 127.0.0.1); one other hosts '
                   'can reach needs --allow-remote')
    p.add_argument('--allow-remote', action='store_true',
                   help='let the live_bridge bind an address other hosts can reach: they '
                   'connect without authentication (docs/security.md)')
    p.add_argument('--allow-parameter-writes', action='store_true',
                   help="let the live view's clients set the controller's parameters (off: "
                   'they read them; docs/security.md)')
    p.add_argument('--namespace', metavar='NS', default='/',
                   help='namespace of every node of the run (default: /); the same as '
                   '--ros-args -r __ns:=NS')
    p.add_argument('--no-progress', dest='progress', action='store_false',
                   help='do not show the tau covered while running')
    p.add_argument('--timeout', type=float, default=3600.0,
                   help='give up after this many wall seconds (default 3600)')
    return p


def command(out: str, periods: float, params: Optional[str] = None,
            overrides: Sequence[str] = (), mode: Optional[str] = None,
            plant: Optional[str] = None, live: Optional[int] = None,
            namespace: Optional[str] = None, progress: bool = True,
            timeout: Optional[float] = None, live_address: Optional[str] = None,
            allow_remote: bool = False, allow_parameter_writes: bool = False) -> List[str]:
    """Write the arguments of run_experiment for these options.

    The keywords are those of :func:`~truss_bringup.run_experiment.run_experiment` (its
    ``live_access`` as ``live_address``, ``allow_remote``, ``allow_parameter_writes``); None
    or False leaves an option at its default.
    """
    args = ['--out', str(out), '--periods', repr(float(periods))]
    if params is not None:
        args += ['--params', str(params)]
    for item in overrides:
        args += ['--set', item]
    for option, value in (('--mode', mode), ('--plant', plant), ('--live', live),
                          ('--live-address', live_address), ('--namespace', namespace),
                          ('--timeout', timeout)):
        if value is not None:
            args += [option, str(value)]
    args += [flag for flag, on in (('--allow-remote', allow_remote),
                                   ('--allow-parameter-writes', allow_parameter_writes)) if on]
    return args if progress else args + ['--no-progress']


def live_access(args: argparse.Namespace) -> dict:
    """Return the live bridge's parameters the options set (``describe``'s ``live_access``)."""
    given = {'address': args.live_address, 'allow_remote': args.allow_remote or None,
             'allow_parameter_writes': args.allow_parameter_writes or None}
    return {name: value for name, value in given.items() if value is not None}


def split_ros_arguments(argv: Sequence[str]) -> Tuple[List[str], Optional[str]]:
    """Split off the ROS arguments: (the others, the namespace of ``-r __ns:=NS`` or None).

    ROS arguments run from ``--ros-args`` to ``--`` or the end; of them run_experiment takes
    the namespace remapping only (ValueError for any other).
    """
    rest: List[str] = []
    namespace = None
    args = iter(argv)
    for arg in args:
        if arg != '--ros-args':
            rest.append(arg)
            continue
        for ros_arg in args:
            if ros_arg == '--':
                break
            rule = next(args, '') if ros_arg in ('-r', '--remap') else ''
            if not rule.startswith('__ns:='):
                raise ValueError(f"--ros-args {ros_arg} {rule}".rstrip() + ': run_experiment '
                                 'takes only the namespace (-r __ns:=NS) as a ROS argument')
            namespace = rule[len('__ns:='):]
    return rest, namespace


def main(argv: Optional[List[str]] = None) -> int:
    p = parser()
    try:
        rest, ros_namespace = split_ros_arguments(sys.argv[1:] if argv is None else argv)
    except ValueError as exc:
        p.error(str(exc))
    args = p.parse_args(rest)
    if ros_namespace is not None and args.namespace not in ('/', ros_namespace):
        p.error(f'--namespace {args.namespace} and --ros-args -r __ns:={ros_namespace} differ')
    return run_experiment(args.out, args.periods, args.params, args.overrides, args.mode,
                          args.plant, args.live, ros_namespace or args.namespace,
                          args.progress, args.timeout, live_access(args))


if __name__ == '__main__':
    sys.exit(main())
