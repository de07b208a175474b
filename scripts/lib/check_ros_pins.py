#!/usr/bin/env python3
"""Fail unless every installed ros-* distribution is exactly its pin in constraints.txt.

Unpinned ros-* names on PyPI can resolve to a newer ROS distro than Jazzy
(e.g. Kilted's ros-rcutils 6.9.x), which silently breaks ABI. Run with the
workspace venv's interpreter.

Usage: python check_ros_pins.py CONSTRAINTS_FILE
Exit status 0 if all match, 1 otherwise (each offender is named on stderr).
"""

from importlib import metadata
import re
import sys


def canon(name: str) -> str:
    return re.sub(r'[-_.]+', '-', name).lower()


def read_pins(path: str) -> dict:
    pins = {}
    with open(path) as f:
        for raw in f:
            line = raw.split('#', 1)[0].strip()
            if not line:
                continue
            m = re.fullmatch(r'([A-Za-z0-9][A-Za-z0-9._-]*)\s*==\s*([^\s;]+)', line)
            if not m:
                raise SystemExit(f'{path}: not an exact pin: {raw.rstrip()!r}')
            pins[canon(m.group(1))] = m.group(2)
    return pins


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    pins = read_pins(sys.argv[1])
    problems, checked = [], 0
    seen = set()
    for dist in metadata.distributions():
        name = canon(dist.metadata['Name'] or '')
        if not name.startswith('ros-') or name in seen:
            continue
        seen.add(name)
        checked += 1
        want = pins.get(name)
        if want is None:
            problems.append(f'{name} {dist.version} is installed but not pinned in {sys.argv[1]}')
        elif dist.version != want:
            problems.append(f'{name} is {dist.version} but {sys.argv[1]} pins {want}')
    missing = sorted(n for n in pins if n.startswith('ros-') and n not in seen)
    for name in missing:
        problems.append(f'{name} is pinned to {pins[name]} but not installed')
    if problems:
        for p in problems:
            print(f'check_ros_pins: ERROR: {p}', file=sys.stderr)
        print('check_ros_pins: the venv does not match the pinned ROS 2 Jazzy set; '
              'delete .venv and re-run scripts/setup', file=sys.stderr)
        return 1
    print(f'check_ros_pins: all {checked} installed ros-* distributions match their pins')
    return 0


if __name__ == '__main__':
    sys.exit(main())
