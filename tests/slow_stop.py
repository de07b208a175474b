"""Run a project executable with one of its methods made slow, for tests/test_stops.py.

    python tests/slow_stop.py --slow MODULE:CLASS.METHOD --main MODULE:FUNCTION \
        --mark PATH [--seconds S] [--release PATH] -- ARGUMENTS...

The process is the executable whose entry point is FUNCTION (``truss_plant.plant_node:main``,
the ``truss_device`` of ``truss_plant.tools.truss_device:main``, ...), run with ARGUMENTS as its
command line, exactly as installed, except that CLASS.METHOD (e.g.
``truss_runtime.managed_node:ManagedNode.destroy_node``, where a node's shutdown starts, or
``TrussPlantNode.configure``, a transition) first writes the mark (JSON: the method and the
time) and then sleeps S seconds (default 60), or until the file ``--release`` names exists,
before it does its work. The test learns from the mark that the process is in that method,
and decides when it goes on: that is how it hits a shutdown or a transition in progress
every time.
"""

import argparse
import functools
import importlib
import json
import os
import sys
import time


def _resolve(spec: str):
    module_name, _, attribute = spec.partition(':')
    owner = importlib.import_module(module_name)
    *path, name = attribute.split('.')
    for part in path:
        owner = getattr(owner, part)
    return owner, name


def make_slow(spec: str, mark: str, seconds: float, release: str = '') -> None:
    """Replace the method ``spec`` by one that writes ``mark``, waits, then calls it.

    It waits ``seconds``, or less once the file ``release`` (if given) exists.
    """
    owner, name = _resolve(spec)
    real = getattr(owner, name)

    @functools.wraps(real)
    def slow(*args, **kwargs):
        with open(mark, 'w', encoding='utf-8') as f:
            json.dump({'method': spec, 'entered': time.time()}, f)
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and not (release and os.path.exists(release)):
            time.sleep(0.01)
        return real(*args, **kwargs)

    setattr(owner, name, slow)


def main() -> int:
    argv = sys.argv[1:]
    split = argv.index('--') if '--' in argv else len(argv)
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--slow', required=True, help='MODULE:CLASS.METHOD to slow down')
    parser.add_argument('--main', required=True, help='MODULE:FUNCTION, the entry point')
    parser.add_argument('--mark', required=True, help='file written when the method starts')
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--release', default='', help='the method goes on once this exists')
    args = parser.parse_args(argv[:split])
    make_slow(args.slow, args.mark, args.seconds, args.release)
    owner, name = _resolve(args.main)
    sys.argv = [name] + argv[split + 1:]
    return getattr(owner, name)()


if __name__ == '__main__':
    sys.exit(main())
