"""Make tests/data/paper_1period.mcap and paper_1period.json, what reading it must give.

The recording is one forcing period of the paper case (fuzzy, lockstep) over ROS, run as
run_experiment runs it, recorded by the real recorder_node in 32 KiB chunks (so that a cut
copy has complete chunks before the cut).

    source scripts/env.sh && ROS_DOMAIN_ID=<yours> python tests/data/make_recording.py OUT_DIR

Never regenerate the committed file to make a test pass: it stands for the files that earlier
versions wrote (tests/test_recorded_data.py).
"""

import hashlib
import json
import os
import sys

import numpy as np

from truss_bringup.experiment import RECORDER_NODE, describe
from truss_bringup.run_experiment import run
from truss_studies.run_log import read_run

PERIODS = 1.0


def fingerprint(log) -> dict:
    """Return what reading the recording gives: counts, a digest of every field, metadata."""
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
    experiment = describe(out_dir, 'config/paper.yaml', [], 'lockstep', PERIODS,
                          recording='paper_1period.mcap')
    code = run(experiment.with_parameters(RECORDER_NODE, chunk_size=32768), progress=False)
    if code != 0:
        return code
    with open(os.path.join(out_dir, 'paper_1period.json'), 'w', encoding='utf-8') as f:
        json.dump(fingerprint(read_run(experiment.recording)), f, indent=1, sort_keys=True)
        f.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1]))
