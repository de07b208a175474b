"""scripts/replay: play a recorded run (MCAP) back onto its ROS topics, as ``ros2 bag play``.

    replay FILE.mcap [--rate R] [--loop] [--clock [HZ]] [--topics T ...] [--start-offset S]
                     [--delay D] [--wait-for-subscribers N] [--wait-for-all-acked MS]

Plays FILE on the ``mcap_player`` node of :mod:`truss_recording.replay`: every message
with its recorded timing, serialized as recorded, with the QoS its publishers offered.

Options as in ``ros2 bag play``: ``--rate``, ``--loop``, ``--clock [HZ]`` (publish /clock at
HZ wall hertz, default 40, with the playback time: the recorded log time now being played;
the recorded /clock is then not replayed, otherwise it is replayed like any topic),
``--topics`` (only these), ``--start-offset`` (seconds into the recording), ``--delay``
(seconds to sleep before playing, each loop) and ``--wait-for-all-acked`` (at the end, wait
up to MS milliseconds, 0 = forever, until every reliable subscriber has acknowledged every
message). Beyond ``ros2 bag play``: ``--wait-for-subscribers N`` starts only once every
replayed topic has N matched subscriptions, so that a volatile subscriber sees the first
message too. Ctrl-C (or SIGTERM) stops cleanly with exit code 0; a missing or unreadable
file or an unknown topic exits with code 2 before anything is published; a publish that
keeps failing for a minute (a stuck subscriber) exits with code 1.
"""

import argparse
import sys
from typing import List, Optional

from truss_recording.replay import PlayOptions, ReplayError, open_recording, play

DEFAULT_CLOCK_HZ = 40.0   # ros2 bag play --clock without a value


def _clock_argv(argv: List[str]) -> List[str]:
    """Let ``--clock`` take an optional HZ also when FILE follows it (``--clock run.mcap``)."""
    out = list(argv)
    for i, arg in enumerate(out):
        if arg == '--clock':
            nxt = out[i + 1] if i + 1 < len(out) else None
            try:
                float(nxt)
            except (TypeError, ValueError):
                out[i] = f'--clock={DEFAULT_CLOCK_HZ:g}'
    return out


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f'must be > 0, got {text}')
    return value


def _non_negative(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f'must be >= 0, got {text}')
    return value


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Parse the command line (see the module docstring)."""
    parser = argparse.ArgumentParser(prog='replay', description=__doc__.split('\n')[0])
    parser.add_argument('file', metavar='FILE.mcap', help='recorded run')
    parser.add_argument('--rate', '-r', type=_positive, default=1.0,
                        help='playback rate: log-time deltas are divided by R (default 1)')
    parser.add_argument('--loop', '-l', action='store_true',
                        help='play again and again until interrupted')
    parser.add_argument('--clock', type=_positive, nargs='?', const=DEFAULT_CLOCK_HZ,
                        metavar='HZ', dest='clock_hz',
                        help='publish /clock with the playback time at HZ wall hertz '
                             f'(default {DEFAULT_CLOCK_HZ:g}); the recorded /clock is not '
                             'replayed then')
    parser.add_argument('--topics', nargs='+', metavar='T', help='replay only these topics')
    parser.add_argument('--start-offset', type=_non_negative, default=0.0, metavar='S',
                        help='start S seconds into the recording (default 0)')
    parser.add_argument('--delay', '-d', type=_non_negative, default=0.0, metavar='D',
                        help='sleep D seconds before playing (each loop)')
    parser.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                        help='start once every replayed topic has N matched subscriptions')
    parser.add_argument('--wait-for-all-acked', type=int, default=-1, metavar='MS',
                        dest='wait_for_all_acked_ms',
                        help='at the end wait up to MS ms (0: forever) for every reliable '
                             'subscriber to acknowledge every message (default: do not wait)')
    args = parser.parse_args(_clock_argv(sys.argv[1:] if argv is None else argv))
    if args.wait_for_all_acked_ms < -1:
        parser.error('--wait-for-all-acked: MS must be >= 0')
    return args


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of ``replay``; return its exit code.

    0 when played or interrupted, 2 when the file cannot be played, 1 when a publish keeps
    failing.
    """
    args = parse_args(argv)
    options = PlayOptions(rate=args.rate, loop=args.loop, clock_hz=args.clock_hz,
                          topics=args.topics, start_offset=args.start_offset,
                          delay=args.delay, wait_for_subscribers=args.wait_for_subscribers,
                          wait_for_all_acked_ms=args.wait_for_all_acked_ms)
    try:
        recording = open_recording(
            args.file, options, lambda text: print(f'replay: warning: {text}', file=sys.stderr))
    except ReplayError as exc:
        print(f'replay: error: {exc}', file=sys.stderr)
        return 2
    try:
        play(recording, options)
    except ReplayError as exc:
        print(f'replay: error: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
