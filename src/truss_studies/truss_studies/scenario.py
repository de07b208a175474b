"""The closed loop a parameter tree describes: plant config and controller, validated.

Parameter files are read by :mod:`truss_runtime.param_files`; this module turns the tree
into a :class:`PlantConfig` and a controller, with every node parameter validated as
the nodes validate them.
"""

import argparse
from typing import List, Optional, Sequence

from fuzzy_fl_controller.core.closed_loop import check_compatible
from fuzzy_fl_controller.core.controller import Controller, controller_params, law_names
from fuzzy_fl_controller.core.laws import PluginError
from fuzzy_fl_controller.parameters import CONTROLLER_NODE, controller_node_params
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
from truss_runtime.params import ParameterError, pick, validate

__all__ = ['CONTROLLER_NODE', 'PLANT_NODE', 'add_modes_argument', 'configs_from_tree',
           'effective_parameters', 'load_scenario']


def load_scenario(params_file: Optional[str], overrides: List[str]):
    """Return (plant config, controller, parameter tree) of a parameter file plus overrides.

    Parameters
    ----------
    params_file : str or None
        A ROS 2 parameter file; None: the defaults (the paper's case).
    overrides : list of str
        ``NODE.PARAM=VALUE`` items (:func:`truss_runtime.param_files.apply_overrides`).

    Returns
    -------
    tuple
        (PlantConfig, Controller, dict), as :func:`configs_from_tree` plus
        the tree.

    Raises
    ------
    ParameterFileError
        For a file that cannot be read, is not YAML or not a parameter file (the message
        names the file), or an override not of the form ``NODE.PARAM=VALUE``.
    ParameterError
        For a value that is not accepted (the message names the parameter), as
        :func:`configs_from_tree`.
    """
    tree = apply_overrides(load_parameter_file(params_file), overrides)
    return configs_from_tree(tree) + (tree,)


def configs_from_tree(tree: dict, plant_specs=None):
    """Return (plant config, controller) of a parameter tree, every node parameter validated.

    Parameters
    ----------
    tree : dict
        {node_key: {param: value}} for the plant node, the controller node and ``/**``.
    plant_specs : sequence of ParamSpec, optional
        The parameters the plant-side node declares (default ``plant_node``'s;
        ``driver_node`` adds the adapter's).

    Returns
    -------
    tuple
        (PlantConfig, Controller).

    Raises
    ------
    ParameterFileError
        For an entry of an unknown node.
    ParameterError
        For an invalid value, timing parameters on which the two nodes disagree, or a plant
        and controller that do not fit together (Omega, the rates).
    """
    if plant_specs is None:
        plant_specs = PLANT_NODE_PARAMS
    unknown = sorted(set(tree) - {WILDCARD, PLANT_NODE, CONTROLLER_NODE})
    if unknown:
        raise ParameterFileError(
            f"parameters for unknown node '{unknown[0]}'; nodes are "
            f'{PLANT_NODE}, {CONTROLLER_NODE} and {WILDCARD}')
    plant_values = validate(plant_specs, node_parameters(tree, PLANT_NODE), owner=PLANT_NODE)
    controller_values = validate(controller_node_params(),
                                 node_parameters(tree, CONTROLLER_NODE), owner=CONTROLLER_NODE)
    plant = PlantConfig.from_dict(pick(PLANT_PARAMS, plant_values))
    controller = Controller.from_dict(pick(controller_params(), controller_values))
    for name in ('control_rate_factor', 'time_mode', 'seconds_per_tau'):
        if plant_values[name] != controller_values[name]:
            raise ParameterError(name, controller_values[name],
                                 f'differs between the nodes ({PLANT_NODE}: '
                                 f'{plant_values[name]!r}, {CONTROLLER_NODE}: '
                                 f'{controller_values[name]!r}): set it once, under /**')
    check_compatible(plant, controller)
    return plant, controller


def effective_parameters(plant: PlantConfig, controller: Controller) -> str:
    """Return the full parameter set of a run as the text of a ROS 2 parameter file."""
    return to_parameter_yaml({PLANT_NODE: plant.as_dict(),
                              CONTROLLER_NODE: controller.config.as_dict()})


def add_modes_argument(parser: argparse.ArgumentParser,
                       default: Optional[Sequence[str]] = None) -> None:
    """Add ``--modes M ...``: the control laws to run, each a registered one.

    The choices are the registered laws, plugins included (:func:`law_names`), read now: a
    control-law plugin that cannot be loaded ends the command here, before anything starts,
    with one line ``COMMAND: error: ...`` naming the plugin, its entry point and why, and exit
    code 2 (``parser.exit``), as a bad parameter does later.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser; the value arrives as ``modes`` (a list).
    default : sequence of str, optional
        The modes run without the option (default: every registered law).
    """
    try:
        names = law_names()
    except PluginError as exc:
        command = parser.prog.split()[0]             # 'sweep', not 'sweep montecarlo'
        parser.exit(2, f'{command}: error: {exc}\n')
    parser.add_argument('--modes', nargs='+', choices=names,
                        default=list(names if default is None else default),
                        help='control laws to run (the registered ones, docs/control_laws.md)')
