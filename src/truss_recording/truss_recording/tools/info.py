"""scripts/info: what ``ros2 bag info`` prints about a recording, plus the run's metadata.

    info FILE.mcap

Files, size, storage, duration, start and end, messages; per topic type, count, serialization
format and rate; then whether the file is finished (an unfinished one, whose recorder was
killed, is read up to its last complete record, and info says so), the run metadata (time
mode, periods, git revision) and the run's parameter file
(:func:`truss_recording.info.describe`). Exit 0, or 2 when FILE cannot be read.
"""

import argparse
import sys
from typing import List, Optional

from truss_recording.info import describe
from truss_recording.reader import McapReadError


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='info', description=__doc__.split('\n')[0])
    parser.add_argument('file', metavar='FILE.mcap', help='recorded run')
    args = parser.parse_args(argv)
    try:
        text = describe(args.file)
    except McapReadError as exc:
        print(f'info: error: {exc}', file=sys.stderr)
        return 2
    sys.stdout.write(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
