"""What the bench's sections share: the paper case, its parameter file, statistics, tables."""

import math
import os
import time
from typing import Callable, Iterable, Optional, Tuple

import numpy as np

from fuzzy_fl_controller.core.controller import ControllerConfig
from truss_plant.core.model import PlantConfig
from truss_runtime import param_files

ROOT = os.environ.get('TRUSS_FUZZY_FL_ROOT') or os.getcwd()
PAPER_YAML = param_files.packaged_parameter_file('truss_bringup')   # installed config/paper.yaml
NODE_EXECUTOR = 'EventsExecutor'     # what spin_node runs the nodes on: the floor's executor


def paper_file() -> Optional[str]:
    """Return the paper's parameter file, or None where it is not installed (the defaults)."""
    return PAPER_YAML if os.path.exists(PAPER_YAML) else None


def paper_case(mode: str = 'fuzzy') -> Tuple[PlantConfig, ControllerConfig]:
    """Return the plant and controller configurations of config/paper.yaml in ``mode``."""
    from truss_studies.scenario import load_scenario
    plant, controller, _ = load_scenario(paper_file(), [f"fuzzy_fl_controller.mode='{mode}'"])
    return plant, controller.config


def paper_parameter(name: str, default):
    """Return a ``/**`` parameter of config/paper.yaml (``default`` when the file lacks it)."""
    tree = param_files.load_parameter_file(paper_file())
    return tree.get('/**', {}).get(name, default)


def ros_environment() -> None:
    """Use localhost discovery unless the caller chose otherwise (scripts/env.sh sets it)."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def best_of(repeat: int, func: Callable[[], object]) -> float:
    """Return the smallest wall time in s of ``repeat`` calls (the least disturbed by load)."""
    best = math.inf
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        func()
        best = min(best, time.perf_counter() - t0)
    return best


def percentiles_us(values_ns: Iterable[float]) -> dict:
    """Return median, p99, mean, min and max of nanosecond values, in microseconds."""
    v = np.asarray(values_ns, dtype=float) * 1e-3
    if not len(v):
        return {'count': 0, 'p50_us': None, 'p99_us': None, 'mean_us': None,
                'min_us': None, 'max_us': None}
    return {'count': int(len(v)), 'p50_us': float(np.median(v)),
            'p99_us': float(np.percentile(v, 99)), 'mean_us': float(np.mean(v)),
            'min_us': float(np.min(v)), 'max_us': float(np.max(v))}


def fmt(value, spec: str = '.0f') -> str:
    """Format ``value`` for a table cell ('-' for None)."""
    return '-' if value is None else format(value, spec)
