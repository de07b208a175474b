"""scripts/simulate: the closed loop offline, from the same parameter YAML the nodes read.

    simulate --params FILE [--set NODE.PARAM=VALUE ...] --periods N --out DIR

Writes DIR/trajectory.csv (tau,x,x_dot,force at every plant step), DIR/metrics.json and
DIR/parameters.yaml (the effective parameters, a valid ROS 2 parameter file). A run that
diverges is a result: it ends at the first state beyond the divergence bound, its files hold
the samples before, metrics.json says ``"diverged": true`` and the tau (a line on stderr
too), exit 0. A run too large for this machine's memory is refused before it starts (exit 2,
with the size it would need), and so are bad parameters and a control-law plugin that cannot
be loaded. A control sample whose force is not finite gets the safe command (zero force), as
over ROS; their number goes to stderr.
"""

import argparse
import json
import sys
from typing import List, Optional

from fuzzy_fl_controller.core.closed_loop import simulate, theorem_numbers
from fuzzy_fl_controller.core.metrics import compute_metrics
from truss_runtime.param_files import add_parameter_arguments
from truss_studies.outputs import write_outputs
from truss_studies.scenario import effective_parameters, load_scenario


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='simulate', description=__doc__.split('\n')[0])
    add_parameter_arguments(parser)
    parser.add_argument('--periods', type=float, required=True,
                        help='forcing periods 2 pi/Omega to simulate')
    parser.add_argument('--out', required=True, metavar='DIR', help='output directory')
    args = parser.parse_args(argv)
    try:
        plant, controller, _ = load_scenario(args.params, args.overrides)
        traj = simulate(plant, controller, args.periods)
    except ValueError as exc:  # ParameterError, ParameterFileError, PluginError
        print(f'simulate: error: {exc}', file=sys.stderr)
        return 2
    metrics = compute_metrics(traj.x, traj.force, controller.config.x_desired[0],
                              traj.diverged_tau)
    metrics.update(theorem_numbers(traj, plant, controller.config))      # docs/theorem.md
    write_outputs(args.out, traj, metrics, effective_parameters(plant, controller))
    print(json.dumps(metrics, indent=2))
    if traj.safe_commands:
        print(f'simulate: warning: {traj.safe_commands} control samples got the safe command '
              "(zero force): the law's force was not finite (force_non_finite)",
              file=sys.stderr)
    if traj.diverged_tau is not None:
        print(f'simulate: the run diverged at tau = {traj.diverged_tau:.9g} (step '
              f'{len(traj.x)}): metrics of the {len(traj.x)} samples before, max_abs_error '
              'inf', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
