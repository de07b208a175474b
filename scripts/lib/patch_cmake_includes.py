#!/usr/bin/env python3
"""Point the ROS wheels' exported CMake include dirs at *this* interpreter.

The ros-* PyPI wheels were built in a manylinux container, so their exported
CMake targets (notably ``<pkg>::<pkg>__rosidl_generator_py`` in
``<prefix>/share/*/cmake/*.cmake``) list include directories such as
``/opt/python/cp311-cp311/include/python3.11`` and
``/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include``.
CMake rejects imported targets whose INTERFACE_INCLUDE_DIRECTORIES do not
exist, so any interface package depending on them fails to configure.

This rewrites every such entry that does not exist on disk to the running
interpreter's ``sysconfig`` include dir resp. ``numpy.get_include()``.
Idempotent: files are only rewritten when their content changes.

Usage: python patch_cmake_includes.py [PREFIX]   (default: sys.prefix)
"""

import os
from pathlib import Path
import re
import sys
import sysconfig

import numpy

PY_INCLUDE_RE = re.compile(r'^/.*/include/python3\.\d+$')
NUMPY_INCLUDE_RE = re.compile(r'^/.*/site-packages/numpy/(?:_core|core)/include$')
# One INTERFACE_INCLUDE_DIRECTORIES "a;b;c" value (possibly inside set_target_properties).
PROPERTY_RE = re.compile(r'(INTERFACE_(?:SYSTEM_)?INCLUDE_DIRECTORIES\s+")([^"]*)(")')


def main() -> int:
    prefix = Path(sys.argv[1] if len(sys.argv) > 1 else sys.prefix).resolve()
    py_include = sysconfig.get_paths()['include']
    np_include = numpy.get_include()
    for needed, what in ((py_include, 'Python.h'), (np_include, 'numpy/arrayobject.h')):
        if not (Path(needed) / what).is_file():
            print(f'patch_cmake_includes: {needed}/{what} not found '
                  '(Python development headers missing?)', file=sys.stderr)
            return 1

    def fix(entry: str) -> str:
        if not entry or os.path.isdir(entry) or entry.startswith('$'):
            return entry
        if PY_INCLUDE_RE.match(entry):
            return py_include
        if NUMPY_INCLUDE_RE.match(entry):
            return np_include
        return entry

    changed = scanned = 0
    unresolved = set()
    for path in sorted(prefix.glob('share/*/cmake/*.cmake')):
        scanned += 1
        text = path.read_text()
        if 'INCLUDE_DIRECTORIES' not in text:
            continue

        def repl(m: re.Match) -> str:
            entries = [fix(e) for e in m.group(2).split(';')]
            for e in entries:
                if e.startswith('/') and not os.path.isdir(e):
                    unresolved.add(e)
            return m.group(1) + ';'.join(entries) + m.group(3)

        new = PROPERTY_RE.sub(repl, text)
        if new != text:
            tmp = path.with_name(path.name + '.tmp')
            tmp.write_text(new)
            os.replace(tmp, path)
            changed += 1
    print(f'patch_cmake_includes: scanned {scanned} files under {prefix}/share, '
          f'rewrote {changed} (python include {py_include}, numpy include {np_include})')
    for e in sorted(unresolved):
        print(f'patch_cmake_includes: warning: include dir still missing: {e}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
