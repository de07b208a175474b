"""The files of a run directory, as ``simulate`` and ``run_experiment`` write them."""

import json
import os

import numpy as np

from fuzzy_fl_controller.core.closed_loop import Trajectory


def write_outputs(out_dir: str, traj: Trajectory, metrics: dict, params_yaml: str) -> None:
    """Write trajectory.csv, metrics.json and parameters.yaml into ``out_dir``."""
    os.makedirs(out_dir, exist_ok=True)
    np.savetxt(os.path.join(out_dir, 'trajectory.csv'),
               np.column_stack([traj.tau, traj.x, traj.x_dot, traj.force]),
               delimiter=',', header='tau,x,x_dot,force', comments='', fmt='%.17g')
    with open(os.path.join(out_dir, 'metrics.json'), 'w', encoding='utf-8') as f:
        json.dump(metrics, f, indent=2)
        f.write('\n')
    with open(os.path.join(out_dir, 'parameters.yaml'), 'w', encoding='utf-8') as f:
        f.write(params_yaml)
