"""scripts/recover: rewrite an MCAP file whose recorder died into a complete, indexed one.

    recover IN.mcap OUT.mcap

Keeps every message that reached the disk (up to the last complete record), writes summary,
index and footer and rebuilds the rosbag2 metadata record
(:func:`truss_recording.recover.recover`); prints how many messages it kept and where
the input ended. Exit 0 when recovered, 2 when IN cannot be read or OUT exists.
"""

import argparse
import sys
from typing import List, Optional

from truss_recording.reader import McapReadError
from truss_recording.recover import recover


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='recover', description=__doc__.split('\n')[0])
    parser.add_argument('source', metavar='IN.mcap', help='the unfinished recording')
    parser.add_argument('output', metavar='OUT.mcap', help='the file to write (must not exist)')
    args = parser.parse_args(argv)
    try:
        report = recover(args.source, args.output)
    except McapReadError as exc:
        print(f'recover: error: {exc}', file=sys.stderr)
        return 2
    except FileExistsError:
        print(f'recover: error: {args.output} exists; recover never overwrites a file',
              file=sys.stderr)
        return 2
    print(report.text())
    return 0


if __name__ == '__main__':
    sys.exit(main())
