#!/usr/bin/env python3
"""Write a full constraints file from a working venv (run with that venv's python).

Pins every distribution that pip installed (INSTALLER == pip), including
setuptools but not pip itself. The ``<name>-<ver>-py3.11.egg-info`` metadata
that the ros-* wheels carry inside them (rclpy, std_msgs, ...) are not PyPI
distributions and are skipped.

Usage: .venv/bin/python scripts/lib/freeze_constraints.py > constraints.txt
"""

from importlib import metadata
import re
import sys

HEADER = """\
# Full pin of every Python distribution in the workspace venv (ROS 2 Jazzy from PyPI wheels).
# Used as:  pip install -r requirements.txt -c constraints.txt   (see scripts/setup).
# scripts/setup fails if any installed ros-* distribution differs from its pin here.
#
# Regenerate (only from a venv that builds and passes scripts/test):
#   .venv/bin/python scripts/lib/freeze_constraints.py > constraints.txt.new \\
#     && mv constraints.txt.new constraints.txt
# To bump something: edit requirements.txt/this file, rm -rf .venv, scripts/setup,
# scripts/test, then regenerate as above.
# Python: {py} ({plat})
"""


def main() -> int:
    pins = {}
    for dist in metadata.distributions():
        name = dist.metadata['Name']
        if not name:
            continue
        installer = (dist.read_text('INSTALLER') or '').strip()
        if installer != 'pip':
            continue
        key = re.sub(r'[-_.]+', '-', name).lower()
        if key == 'pip':
            continue
        pins[key] = (name, dist.version)
    sys.stdout.write(HEADER.format(py='.'.join(map(str, sys.version_info[:3])),
                                   plat=sys.platform))
    for key in sorted(pins):
        name, version = pins[key]
        sys.stdout.write(f'{name}=={version}\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
