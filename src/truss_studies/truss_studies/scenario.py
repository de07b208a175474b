"""The closed loop a parameter tree describes: plant config and controller, validated.

Parameter files are read by :mod:`truss_runtime.param_files`; this module turns the tree
into a :class:`PlantConfig` and a controller, with every node parameter validated as
the nodes validate them.
"""

from typing import List, Optional

from fuzzy_fl_controller.core.closed_loop import check_compatible
from fuzzy_fl_controller.core.control_law import CONTROLLER_PARAMS, FuzzyFeedbackLinearization
from fuzzy_fl_controller.parameters import CONTROLLER_NODE, CONTROLLER_NODE_PARAMS
from truss_plant.core.model import PLANT_PARAMS, PlantConfig
from truss_plant.parameters import PLANT_NODE, PLANT_NODE_PARAMS
from truss_runtime.param_files import (
    WILDCARD,
    ParameterFileError,
    apply_overrides,
    load_parameter_file,
    node_parameters,
    to_parameter_yaml,
)
from truss_runtime.params import pick, validate

__all__ = ['CONTROLLER_NODE', 'PLANT_NODE', 'configs_from_tree', 'effective_parameters',
           'load_scenario']


def load_scenario(params_file: Optional[str], overrides: List[str]):
    """(plant config, controller, parameter tree) from a YAML file plus overrides."""
    tree = apply_overrides(load_parameter_file(params_file), overrides)
    return configs_from_tree(tree) + (tree,)


def configs_from_tree(tree: dict, plant_specs=None):
    """(plant config, controller) from a parameter tree; every node parameter validated.

    ``plant_specs``: the parameters the plant-side node declares (default ``plant_node``'s;
    ``driver_node`` adds the adapter's).
    """
    if plant_specs is None:
        plant_specs = PLANT_NODE_PARAMS
    unknown = sorted(set(tree) - {WILDCARD, PLANT_NODE, CONTROLLER_NODE})
    if unknown:
        raise ParameterFileError(
            f"parameters for unknown node '{unknown[0]}'; nodes are "
            f'{PLANT_NODE}, {CONTROLLER_NODE} and {WILDCARD}')
    plant_values = validate(plant_specs, node_parameters(tree, PLANT_NODE), owner=PLANT_NODE)
    controller_values = validate(CONTROLLER_NODE_PARAMS,
                                 node_parameters(tree, CONTROLLER_NODE), owner=CONTROLLER_NODE)
    plant = PlantConfig.from_dict(pick(PLANT_PARAMS, plant_values))
    controller = FuzzyFeedbackLinearization.from_dict(pick(CONTROLLER_PARAMS, controller_values))
    for name in ('control_rate_factor', 'time_mode', 'seconds_per_tau'):
        if plant_values[name] != controller_values[name]:
            raise ValueError(f'{name} differs between the nodes ({plant_values[name]!r} and '
                             f'{controller_values[name]!r}): set it once, under /**')
    check_compatible(plant, controller)
    return plant, controller


def effective_parameters(plant: PlantConfig, controller: FuzzyFeedbackLinearization) -> str:
    """The full parameter set of a run as a ROS 2 parameter file."""
    return to_parameter_yaml({PLANT_NODE: plant.as_dict(),
                              CONTROLLER_NODE: controller.config.as_dict()})
