"""ROS 2 parameter files as the offline tools read them, and the run configuration they give.

The same YAML the nodes get with ``--ros-args --params-file``::

    /**:
      ros__parameters: {omega: 0.5}
    truss_plant:
      ros__parameters: {gamma: 0.02}

An entry ``/**`` applies to every node; an entry named after a node (``name`` or ``/name``)
applies to that node and wins over ``/**``. ``--set NODE.PARAM=VALUE`` overrides (VALUE is
parsed as YAML; NODE may be ``/**``).
"""

import argparse
import os
import re
from typing import Dict, Iterable, List, Mapping, Optional

import yaml

from fuzzy_fl_controller.closed_loop import check_compatible
from fuzzy_fl_controller.control_law import CONTROLLER_PARAMS, FuzzyFeedbackLinearization
from fuzzy_fl_controller.node_parameters import CONTROLLER_NODE_PARAMS
from truss_plant.model import PLANT_PARAMS, PlantConfig
from truss_plant.node_parameters import PLANT_NODE_PARAMS
from truss_plant.parameters import pick, validate

PLANT_NODE = 'truss_plant'
CONTROLLER_NODE = 'fuzzy_fl_controller'
WILDCARD = '/**'


class _RosYamlLoader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e6`` and ``.5`` as floats, as rcl's parser does."""


_RosYamlLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)$'
               r'|^[-+]?(?:[0-9]*\.[0-9]+|[0-9]+\.[0-9]*)$'),
    list('-+0123456789.'))


def read_yaml(text_or_stream):
    """Parse YAML with the number rules of ROS 2 parameter files."""
    return yaml.load(text_or_stream, Loader=_RosYamlLoader)


class ParameterFileError(ValueError):
    """A parameter file or override that cannot be used; the message says where and why."""


def load_parameter_file(path: Optional[str]) -> Dict[str, dict]:
    """Read a ROS 2 parameter YAML into {node_key: {param: value}} (keys without '/')."""
    if path is None:
        return {}
    try:
        with open(path, encoding='utf-8') as stream:
            data = read_yaml(stream)
    except OSError as exc:
        raise ParameterFileError(f'cannot read parameter file {path}: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise ParameterFileError(f'parameter file {path} is not valid YAML: {exc}') from None
    return parse_parameter_tree(data, source=path)


def parse_parameter_tree(data, source: str = '<yaml>') -> Dict[str, dict]:
    """Validate the structure ``node: {ros__parameters: {...}}`` and normalise node keys."""
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ParameterFileError(f'{source}: top level must map node names to '
                                 "'ros__parameters' entries")
    result: Dict[str, dict] = {}
    for node, entry in data.items():
        key = _node_key(str(node))
        if not isinstance(entry, dict) or 'ros__parameters' not in entry:
            raise ParameterFileError(f"{source}: entry '{node}' has no 'ros__parameters' map")
        params = entry['ros__parameters'] or {}
        if not isinstance(params, dict):
            raise ParameterFileError(f"{source}: '{node}.ros__parameters' must be a map")
        result.setdefault(key, {}).update(params)
    return result


def _node_key(name: str) -> str:
    return WILDCARD if name == WILDCARD else name.strip('/')


def apply_overrides(tree: Dict[str, dict], overrides: Iterable[str]) -> Dict[str, dict]:
    """Return a copy of ``tree`` with ``NODE.PARAM=VALUE`` overrides applied."""
    result = {node: dict(params) for node, params in tree.items()}
    for item in overrides:
        target, sep, text = item.partition('=')
        node, dot, param = target.rpartition('.')
        if not sep or not dot or not node or not param:
            raise ParameterFileError(f"--set '{item}': expected NODE.PARAM=VALUE, e.g. "
                                     'fuzzy_fl_controller.mode=fl')
        try:
            value = read_yaml(text)
        except yaml.YAMLError as exc:
            raise ParameterFileError(f"--set '{item}': VALUE is not valid YAML: {exc}") from None
        result.setdefault(_node_key(node), {})[param] = value
    return result


def node_parameters(tree: Mapping[str, dict], node: str) -> dict:
    """Parameters that apply to ``node``: ``/**`` first, then the node's own entry."""
    merged = dict(tree.get(WILDCARD, {}))
    merged.update(tree.get(node, {}))
    return merged


def to_parameter_yaml(params_by_node: Mapping[str, Mapping]) -> str:
    """Render {node: params} as a ROS 2 parameter file."""
    doc = {node: {'ros__parameters': dict(params)} for node, params in params_by_node.items()}
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def packaged_parameter_file(name: str = 'paper.yaml') -> str:
    """A parameter file shipped in the package's ``config/`` (the paper case by default).

    Found through the ament index (``share/fuzzy_fl_controller/config``), as ``ros2 launch``
    finds it, so the installed tools work outside the checkout.
    """
    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory('fuzzy_fl_controller'), 'config', name)


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """--params FILE and repeated --set NODE.PARAM=VALUE."""
    parser.add_argument('--params', metavar='FILE',
                        help='ROS 2 parameter YAML (default: the built-in paper case)')
    parser.add_argument('--set', metavar='NODE.PARAM=VALUE', action='append', default=[],
                        dest='overrides', help='override one parameter (repeatable)')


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
