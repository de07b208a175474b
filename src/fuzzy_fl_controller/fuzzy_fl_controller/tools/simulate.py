"""scripts/simulate: the closed loop offline, from the same parameter YAML the nodes read.

    simulate --params FILE [--set NODE.PARAM=VALUE ...] --periods N --out DIR

Writes DIR/trajectory.csv (tau,x,x_dot,force at every plant step), DIR/metrics.json and
DIR/parameters.yaml (the effective parameters, a valid ROS 2 parameter file).
"""

import argparse
import json
import os
import sys
from typing import List, Optional

import numpy as np

from fuzzy_fl_controller import scenario
from fuzzy_fl_controller.closed_loop import (Trajectory, check_compatible, simulate,
                                             theorem_numbers)
from fuzzy_fl_controller.control_law import CONTROLLER_PARAMS, FuzzyFeedbackLinearization
from fuzzy_fl_controller.metrics import compute_metrics
from fuzzy_fl_controller.node_parameters import CONTROLLER_NODE_PARAMS
from truss_plant.model import PLANT_PARAMS, PlantConfig
from truss_plant.node_parameters import PLANT_NODE_PARAMS
from truss_plant.parameters import pick, validate


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """--params FILE and repeated --set NODE.PARAM=VALUE."""
    parser.add_argument('--params', metavar='FILE',
                        help='ROS 2 parameter YAML (default: the built-in paper case)')
    parser.add_argument('--set', metavar='NODE.PARAM=VALUE', action='append', default=[],
                        dest='overrides', help='override one parameter (repeatable)')


def load_scenario(params_file: Optional[str], overrides: List[str]):
    """(plant config, controller, parameter tree) from a YAML file plus overrides."""
    tree = scenario.apply_overrides(scenario.load_parameter_file(params_file), overrides)
    return configs_from_tree(tree) + (tree,)


def configs_from_tree(tree: dict, plant_specs=PLANT_NODE_PARAMS):
    """(plant config, controller) from a parameter tree; every node parameter validated.

    ``plant_specs``: the parameters the plant-side node declares (``driver_node`` adds
    the adapter's).
    """
    unknown = sorted(set(tree) - {scenario.WILDCARD, scenario.PLANT_NODE,
                                  scenario.CONTROLLER_NODE})
    if unknown:
        raise scenario.ParameterFileError(
            f"parameters for unknown node '{unknown[0]}'; nodes are "
            f'{scenario.PLANT_NODE}, {scenario.CONTROLLER_NODE} and {scenario.WILDCARD}')
    plant_values = validate(plant_specs,
                            scenario.node_parameters(tree, scenario.PLANT_NODE),
                            owner=scenario.PLANT_NODE)
    controller_values = validate(CONTROLLER_NODE_PARAMS,
                                 scenario.node_parameters(tree, scenario.CONTROLLER_NODE),
                                 owner=scenario.CONTROLLER_NODE)
    plant = PlantConfig.from_dict(pick(PLANT_PARAMS, plant_values))
    controller = FuzzyFeedbackLinearization.from_dict(pick(CONTROLLER_PARAMS, controller_values))
    for name in ('control_rate_factor', 'time_mode', 'seconds_per_tau'):
        if plant_values[name] != controller_values[name]:
            raise ValueError(f'{name} differs between the nodes ({plant_values[name]!r} and '
                             f'{controller_values[name]!r}): set it once, under /**')
    check_compatible(plant, controller)
    return plant, controller


def write_outputs(out_dir: str, traj: Trajectory, metrics: dict, params_yaml: str) -> None:
    """trajectory.csv, metrics.json and parameters.yaml into ``out_dir``."""
    os.makedirs(out_dir, exist_ok=True)
    np.savetxt(os.path.join(out_dir, 'trajectory.csv'),
               np.column_stack([traj.tau, traj.x, traj.x_dot, traj.force]),
               delimiter=',', header='tau,x,x_dot,force', comments='', fmt='%.17g')
    with open(os.path.join(out_dir, 'metrics.json'), 'w', encoding='utf-8') as f:
        json.dump(metrics, f, indent=2)
        f.write('\n')
    with open(os.path.join(out_dir, 'parameters.yaml'), 'w', encoding='utf-8') as f:
        f.write(params_yaml)


def effective_parameters(plant: PlantConfig, controller: FuzzyFeedbackLinearization) -> str:
    """The full parameter set of a run as a ROS 2 parameter file."""
    return scenario.to_parameter_yaml({scenario.PLANT_NODE: plant.as_dict(),
                                       scenario.CONTROLLER_NODE: controller.config.as_dict()})


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='simulate', description=__doc__.split('\n')[0])
    add_scenario_arguments(parser)
    parser.add_argument('--periods', type=float, required=True,
                        help='forcing periods 2 pi/Omega to simulate')
    parser.add_argument('--out', required=True, metavar='DIR', help='output directory')
    args = parser.parse_args(argv)
    try:
        plant, controller, _ = load_scenario(args.params, args.overrides)
        traj = simulate(plant, controller, args.periods)
    except ValueError as exc:  # ParameterError and ParameterFileError are ValueErrors
        print(f'simulate: error: {exc}', file=sys.stderr)
        return 2
    metrics = compute_metrics(traj.x, traj.force, controller.config.x_desired[0])
    metrics.update(theorem_numbers(traj, plant, controller.config))      # docs/theorem.md
    write_outputs(args.out, traj, metrics, effective_parameters(plant, controller))
    print(json.dumps(metrics, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
