"""``truss_device``: the command of the truss rig's emulator (:mod:`truss_plant.hardware.device`).

It parses the options (the truss parameters from ``--params-file``, then from the options
named after them), builds a :class:`~truss_plant.hardware.device.TrussDevice` and runs it
until SIGINT/SIGTERM.
"""

import argparse
import math
import sys
from typing import Tuple

from truss_plant.core.model import PLANT_PARAMS, PlantConfig
from truss_plant.hardware import device_link
from truss_plant.hardware.device import DEFAULT_PORT, DEVICE_PARAMS, TrussDevice
from truss_plant.hardware.link_key import check_bind, load_key
from truss_plant.parameters import PLANT_NODE
from truss_runtime import param_files
from truss_runtime.params import DOUBLE_ARRAY, ParameterError, validate
from truss_runtime.scheduling import set_thread_priority
from truss_runtime.signals import StopRequest
from truss_runtime.status import StatusFile


def load_params_file(path: str) -> dict:
    """Return the truss_plant parameters of a ROS parameter file.

    Read with the project's one reader (:mod:`truss_runtime.param_files`, rcl's number
    rules: ``1e6`` is a float): the entry ``/**`` first, then the node's own over it.

    Raises
    ------
    ValueError
        The file cannot be read or is not a ROS parameter file.
    """
    return param_files.node_parameters(param_files.load_parameter_file(path), PLANT_NODE)



def _option(name: str) -> str:
    return '--' + name.replace('_', '-')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='truss_device', description='Emulated truss rig: the truss model in real time '
        'behind a UDP socket (protocol: docs/interface.md). The truss parameters come from '
        '--params-file, then from their options.')
    parser.add_argument('--port', type=int, default=DEFAULT_PORT,
                        help=f'UDP port to listen on (default {DEFAULT_PORT}; 0: any free '
                        'port, printed at start)')
    parser.add_argument('--bind', default='127.0.0.1',
                        help='address to bind (default 127.0.0.1, loopback only; another '
                        'needs --key-file or --allow-remote)')
    parser.add_argument('--key-file', default='', metavar='PATH', help='the key of a keyed '
                        'link (docs/security.md); the driver reads the same file (key_file)')
    parser.add_argument('--allow-remote', action='store_true', help='bind a non-loopback '
                        '--bind without a key (anyone who reaches it commands the truss)')
    parser.add_argument('--peer', default='', metavar='HOST:PORT', help='the one driver '
                        'address taken (default: the first to send, until silent)')
    parser.add_argument('--peer-timeout', type=float, default=2.0, metavar='S', help='wall '
                        's of silence after which another driver may take it (default 2)')
    parser.add_argument('--params-file', help='ROS parameter file (e.g. config/paper.yaml): '
                        'its /** and truss_plant parameters')
    parser.add_argument('--priority', type=int, default=50, choices=range(0, 100),
                        metavar='0-99', help='SCHED_FIFO priority of the device (default 50, '
                        "as the nodes' thread_priority; 0: the normal scheduler); if the OS "
                        'refuses, it warns and runs at normal priority')
    parser.add_argument('--command-limit', type=float, default=100.0,
                        help='commands with |u| above this are ignored (counted), so that no '
                        'packet can make the state non-finite (default 100, as the plant '
                        "node's command_limit)")
    parser.add_argument('--command-timeout', type=float, default=0.1,
                        help='wall seconds without an actuator packet after which the device '
                        'applies zero force (default 0.1)')
    parser.add_argument('--status-file', default='', metavar='PATH',
                        help='JSON file the device rewrites at each event (address, driver, '
                        'command outages, counters; docs/interface.md) for other processes to '
                        'read; default: none')
    for spec in DEVICE_PARAMS:
        kwargs = dict(nargs=spec.length, type=float) if spec.type == DOUBLE_ARRAY else dict(
            type=float)
        parser.add_argument(_option(spec.name), dest=spec.name, metavar=spec.name.upper(),
                            help=f'{spec.description} (default {spec.default})', **kwargs)
    return parser


def configure(args) -> Tuple[PlantConfig, float]:
    """Return the plant configuration and seconds_per_tau of the options.

    The parameter file (``--params-file``) comes first, the options named after its
    parameters over it. ValueError if a value is invalid.
    """
    values = load_params_file(args.params_file) if args.params_file else {}
    values = {k: v for k, v in values.items() if k in {s.name for s in DEVICE_PARAMS}}
    for spec in DEVICE_PARAMS:
        if getattr(args, spec.name) is not None:
            values[spec.name] = getattr(args, spec.name)
    v = validate(DEVICE_PARAMS, values, owner='truss_device')
    return PlantConfig.from_dict({s.name: v[s.name] for s in PLANT_PARAMS}), \
        v['seconds_per_tau']


def main(argv=None) -> int:
    """Entry point of ``truss_device``: 0 after SIGINT/SIGTERM, 2 on bad options.

    A second SIGINT/SIGTERM while it stops exits at once (130/143, one line on stderr).
    """
    parser = build_parser()
    args = parser.parse_args(argv)

    def log(text: str) -> None:
        print(f'truss_device: {text}', flush=True)

    try:
        config, seconds_per_tau = configure(args)
        for name in ('command_timeout', 'command_limit', 'peer_timeout'):
            value = getattr(args, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"--{name.replace('_', '-')} {value!r} must be positive")
        key = load_key(args.key_file) if args.key_file else None
        check_bind(args.bind, key is not None, args.allow_remote, '--bind', 'use --allow-remote')
        peer = device_link.parse_peer(args.peer) if args.peer else None
        status = StatusFile(args.status_file, 'truss_device')
        device = TrussDevice(config, seconds_per_tau, (args.bind, args.port),
                             args.command_timeout, args.command_limit, log, status, key,
                             args.peer_timeout, peer)
    except (ValueError, ParameterError, OSError) as exc:
        print(f'truss_device: error: {exc}', file=sys.stderr)
        return 2
    StopRequest('truss_device', device.stop).install()
    refused = set_thread_priority(args.priority)
    if refused:
        log(f'priority {args.priority}: SCHED_FIFO refused ({refused}); running at normal '
            'priority')
    log(f'listening on {device.address[0]}:{device.address[1]}, session '
        f'{device.session:#010x}, h = {device.sim.h:.6g} tau, period '
        f'{device.period_ns / 1e6:.6g} ms, ' + ('keyed (HMAC-SHA256)' if key else 'unkeyed'))
    status.update(address=f'{device.address[0]}:{device.address[1]}', session=device.session,
                  keyed=key is not None, priority_refused=refused or None)
    try:
        device.run()
    finally:
        device.close()
        log('stopped; ' + device.summary())
        status.update(counters=dict(device.counters), command_force=device.command_force,
                      final=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
