"""The files of a run directory, as ``simulate`` and ``run_experiment`` write them."""

import json
import os
from typing import Callable, TextIO

import numpy as np

from fuzzy_fl_controller.core.closed_loop import Trajectory


def write_outputs(out_dir: str, traj: Trajectory, metrics: dict, params_yaml: str) -> None:
    """Write trajectory.csv, metrics.json and parameters.yaml into ``out_dir``.

    Raises
    ------
    OSError
        When a file cannot be written (a full disk, a file size limit): its ``filename`` is
        the file, which is removed rather than left incomplete.
    """
    os.makedirs(out_dir, exist_ok=True)
    _write(os.path.join(out_dir, 'trajectory.csv'), lambda f: np.savetxt(
        f, np.column_stack([traj.tau, traj.x, traj.x_dot, traj.force]), delimiter=',',
        header='tau,x,x_dot,force', comments='', fmt='%.17g'))
    _write(os.path.join(out_dir, 'metrics.json'),
           lambda f: f.write(json.dumps(metrics, indent=2) + '\n'))
    _write(os.path.join(out_dir, 'parameters.yaml'), lambda f: f.write(params_yaml))


def _write(path: str, fill: Callable[[TextIO], object]) -> None:
    """Write ``path`` with ``fill(file)``; a write that fails removes it, named in the error."""
    f = open(path, 'w', encoding='utf-8')     # an error here names the file already
    try:
        with f:
            fill(f)
    except OSError as exc:
        os.remove(path)
        raise OSError(exc.errno, f'{exc.strerror} (the incomplete file was removed)',
                      path) from None
