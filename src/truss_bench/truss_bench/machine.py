"""The machine the figures were measured on, and the results file they go to."""

import datetime
import json
import os
import platform
from typing import Dict, Optional

import numpy as np

from truss_bench.common import ROOT
from truss_runtime.provenance import git_revision


def machine_state() -> dict:
    """Return what the numbers depend on: time, load, CPUs, versions, git commit."""
    state = {'timestamp': datetime.datetime.now().astimezone().isoformat(timespec='seconds'),
             'load_average': list(os.getloadavg()), 'cpu_count': os.cpu_count(),
             'cpu_model': _cpu_model(), 'platform': platform.platform(),
             'python': platform.python_version(), 'numpy': np.__version__}
    try:
        import scipy
        state['scipy'] = scipy.__version__
    except ImportError:
        state['scipy'] = None
    revision = git_revision(ROOT)
    state['git_commit'] = None if revision == 'unknown' else revision
    return state


def _cpu_model() -> Optional[str]:
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as f:
            for line in f:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def describe(machine: dict) -> str:
    """Return the one line the bench prints about ``machine`` before its sections."""
    return (f"machine: {machine['cpu_count']} x {machine['cpu_model']}, load average "
            + ' '.join(f'{v:.2f}' for v in machine['load_average'])
            + f", Python {machine['python']}, numpy {machine['numpy']}, "
            f"scipy {machine['scipy']}")


def read_results(path: str) -> dict:
    """Return the results file at ``path`` (``{}`` if there is none or it is unreadable)."""
    try:
        with open(path, encoding='utf-8') as f:
            return json.load(f)
    except (OSError, ValueError):
        return {}


def write_results(path: str, machine: dict, sections: Dict[str, dict]) -> None:
    """Merge ``sections`` into the JSON at ``path`` (other sections kept), with the machine."""
    doc = read_results(path) if os.path.exists(path) else {}
    doc['machine'] = machine
    doc.setdefault('sections', {}).update(sections)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, 'w', encoding='utf-8') as f:
        json.dump(doc, f, indent=2)
        f.write('\n')
