"""How tests/data/paper_1period.mcap was made: one forcing period of the paper case (fuzzy,
lockstep) over ROS, recorded by the real recorder_node in 32 KiB chunks (so that a cut copy
has complete chunks before the cut), plus paper_1period.json, what reading it must give.

    source scripts/env.sh && ROS_DOMAIN_ID=<yours> python tests/data/make_recording.py OUT_DIR

Never regenerate the committed file to make a test pass: it stands for the files that earlier
versions wrote (tests/test_recorded_data.py).
"""

import hashlib
import json
import os
import sys
import time

import numpy as np

from truss_runtime import param_files

from truss_studies import scenario
from truss_studies.run_log import read_run
from truss_runtime.processes import NodeProcess
from truss_bringup.run_experiment import build_parameter_tree, git_revision

PERIODS = 1.0


def fingerprint(log) -> dict:
    """What reading the recording gives: counts, a digest of every field, the metadata."""
    def digest(columns):
        h = hashlib.sha256()
        for name in sorted(columns):
            h.update(name.encode())
            h.update(np.ascontiguousarray(columns[name]).astype(
                str if columns[name].dtype.kind in 'OU' else columns[name].dtype).tobytes())
        return h.hexdigest()
    return {'counts': log.counts,
            'states': digest(log.states), 'commands': digest(log.commands),
            'status': digest(log.status),
            'first_state': {k: float(v[0]) for k, v in log.states.items()},
            'last_state': {k: float(v[-1]) for k, v in log.states.items()},
            'metadata': log.metadata}


def main(out_dir: str) -> int:
    os.makedirs(out_dir, exist_ok=True)
    tree = build_parameter_tree('config/paper.yaml', [], 'lockstep', PERIODS)
    params = os.path.join(out_dir, 'parameters.yaml')
    with open(params, 'w', encoding='utf-8') as f:
        f.write(param_files.to_parameter_yaml(tree))
    plant, _ = scenario.configs_from_tree(tree)
    mcap = os.path.join(out_dir, 'paper_1period.mcap')
    meta = f"['time_mode=lockstep','periods={PERIODS}','git_revision={git_revision()}']"
    recorder = NodeProcess('mcap_recorder', 'truss_recording', 'recorder_node',
                           ['-p', f'output:={mcap}', '-p', f'run_parameters_file:={params}',
                            '-p', f'run_metadata:={meta}', '-p', 'chunk_size:=32768',
                            '-p', f'last_step:={plant.steps_for_periods(PERIODS) - 1}'],
                           os.path.join(out_dir, 'recorder.log'))
    nodes = [NodeProcess(name, pkg, exe, ['--params-file', params],
                         os.path.join(out_dir, f'{name}.log'))
             for name, pkg, exe in (('fuzzy_fl_controller', 'fuzzy_fl_controller',
                                     'controller_node'),
                                    ('truss_plant', 'truss_plant', 'plant_node'))]
    for p in [recorder] + nodes:
        p.start()
    while nodes[-1].poll() is None:
        time.sleep(0.1)
    for p in reversed([recorder] + nodes):
        p.stop()
    with open(os.path.join(out_dir, 'paper_1period.json'), 'w', encoding='utf-8') as f:
        json.dump(fingerprint(read_run(mcap)), f, indent=1, sort_keys=True)
        f.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1]))
