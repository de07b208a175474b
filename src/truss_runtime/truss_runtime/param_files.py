"""ROS 2 parameter files: the one reader of the project, with rcl's rules.

The same YAML the nodes get with ``--ros-args --params-file``::

    /**:
      ros__parameters: {omega: 0.5}
    truss_plant:
      ros__parameters: {gamma: 0.02}

An entry ``/**`` applies to every node; an entry named after a node (``name`` or ``/name``)
applies to that node and wins over ``/**``. A file describes one plant-controller pair,
which may run in a namespace: its entries may name the nodes there (``/rig_a/truss_plant``,
``/**/truss_plant``, as rcl matches them), and read back as those of ``truss_plant``.
``--set NODE.PARAM=VALUE`` overrides (VALUE is parsed as YAML; NODE may be ``/**``).
Numbers follow rcl's parser, so ``1e6`` is a float here as in a node (PyYAML alone reads it
as a string). No rclpy.
"""

import argparse
import os
import re
from typing import Dict, Iterable, Mapping, Optional

import yaml

WILDCARD = '/**'


# libyaml's parser when PyYAML has it: fast, and it refuses more than 1000 levels of nesting
# at once (PyYAML's own parser takes seconds to get that deep and then runs out of stack)
_SAFE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


class _RosYamlLoader(_SAFE_LOADER):
    """The safe loader, also reading ``1e6`` and ``.5`` as floats, as rcl's parser does."""


_RosYamlLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)$'
               r'|^[-+]?(?:[0-9]*\.[0-9]+|[0-9]+\.[0-9]*)$'),
    list('-+0123456789.'))


class YamlTooDeep(yaml.YAMLError):
    """A YAML document nested deeper than Python's recursion limit lets PyYAML follow."""


def read_yaml(text_or_stream):
    """Parse YAML with the number rules of ROS 2 parameter files (``1e6`` is a float).

    Parameters
    ----------
    text_or_stream : str or file
        The YAML text, or a stream to read it from.

    Returns
    -------
    Any
        The document (None for an empty one).

    Raises
    ------
    yaml.YAMLError
        If it is not YAML, or is nested deeper than the parser can follow.
    """
    try:
        return yaml.load(text_or_stream, Loader=_RosYamlLoader)
    except RecursionError:     # PyYAML's own parser recurses once per level of nesting
        raise YamlTooDeep('nested too deeply (more levels than the YAML parser can '
                          'follow)') from None


class ParameterFileError(ValueError):
    """A parameter file or override that cannot be used; the message says where and why."""


def load_parameter_file(path: Optional[str]) -> Dict[str, dict]:
    """Read a ROS 2 parameter file.

    Parameters
    ----------
    path : str or None
        The YAML file; None reads as an empty file.

    Returns
    -------
    dict
        {node_key: {param: value}}, node keys without a leading '/' (``/**`` kept).

    Raises
    ------
    ParameterFileError
        If the file cannot be read, is not UTF-8 text, is not YAML (nested too deeply among
        them), or is not a parameter file.
    """
    if path is None:
        return {}
    try:
        with open(path, encoding='utf-8') as stream:
            data = read_yaml(stream)
    except OSError as exc:
        raise ParameterFileError(f'cannot read parameter file {path}: {exc.strerror}') from None
    except UnicodeDecodeError as exc:
        raise ParameterFileError(f'parameter file {path} is not UTF-8 text (byte '
                                 f'{exc.start}: {exc.reason})') from None
    except yaml.YAMLError as exc:
        raise ParameterFileError(f'parameter file {path} is not valid YAML: {exc}') from None
    return parse_parameter_tree(data, source=path)


def parse_parameter_text(text: str, source: str) -> Dict[str, dict]:
    """Read the text of a parameter file (a recording's ``run_parameters``, say).

    Parameters
    ----------
    text : str
        The YAML text.
    source : str
        Where it came from, for the error messages.

    Returns
    -------
    dict
        As :func:`parse_parameter_tree`.

    Raises
    ------
    ParameterFileError
        If it is not YAML or not a parameter file.
    """
    try:
        data = read_yaml(text)
    except yaml.YAMLError as exc:
        raise ParameterFileError(f'{source} is not valid YAML: {exc}') from None
    return parse_parameter_tree(data, source)


def parse_parameter_tree(data, source: str = '<yaml>') -> Dict[str, dict]:
    """Validate the structure ``node: {ros__parameters: {...}}`` and normalise node keys.

    Parameters
    ----------
    data : Any
        The parsed YAML document (None for an empty one).
    source : str
        Where it came from, for the error messages.

    Returns
    -------
    dict
        {node_key: {param: value}}; entries of ``name`` and ``/name`` merged.

    Raises
    ------
    ParameterFileError
        If the structure is not that of a parameter file.
    """
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ParameterFileError(f'{source}: top level must map node names to '
                                 "'ros__parameters' entries")
    result: Dict[str, dict] = {}
    namespaces: Dict[str, str] = {}
    for node, entry in data.items():
        namespace, key = _split_node_name(str(node))
        first = namespaces.setdefault(key, namespace)
        if key != WILDCARD and first != namespace and '*' not in first + namespace:
            raise ParameterFileError(
                f"{source}: entries for node '{key}' in namespaces '{first}' and "
                f"'{namespace}'; a parameter file describes one plant-controller pair")
        if not isinstance(entry, dict) or 'ros__parameters' not in entry:
            raise ParameterFileError(f"{source}: entry '{node}' has no 'ros__parameters' map")
        params = entry['ros__parameters'] or {}
        if not isinstance(params, dict):
            raise ParameterFileError(f"{source}: '{node}.ros__parameters' must be a map")
        result.setdefault(key, {}).update(_flatten(params, f'{source}: {node}'))
    return result


def _flatten(params: dict, where: str, prefix: str = '') -> dict:
    """Return nested parameter maps as ROS names them: ``{pid: {kp: 1}}`` -> ``pid.kp``."""
    flat = {}
    for name, value in params.items():
        full = f'{prefix}{name}'
        if isinstance(value, dict):
            if not value:
                raise ParameterFileError(f"{where}: '{full}' is an empty map, not a value")
            flat.update(_flatten(value, where, full + '.'))
        else:
            flat[full] = value
    return flat


def _split_node_name(name: str):
    """Split an entry's name into (namespace, node key).

    ``'/rig_a/truss_plant'`` -> ``('/rig_a', 'truss_plant')``; an entry ending in a wildcard
    (``/**``, ``/rig_a/*``) has the key ``/**``.
    """
    parts = [p for p in name.split('/') if p]
    namespace = '/' + '/'.join(parts[:-1])
    if not parts or parts[-1] in ('*', '**'):
        return namespace, WILDCARD
    return namespace, parts[-1]


def _node_key(name: str) -> str:
    return _split_node_name(name)[1]


def in_namespace(tree: Mapping[str, dict], namespace: str) -> Dict[str, dict]:
    """Return ``tree`` with each node's entry keyed by its name in ``namespace``.

    ``truss_plant`` becomes ``/rig_a/truss_plant``, the key rcl applies to that node in
    ``/rig_a``; ``/**`` stays. The root namespace ``/`` keeps the plain names.

    Parameters
    ----------
    tree : mapping
        {node_key: {param: value}}, as :func:`load_parameter_file` returns.
    namespace : str
        The namespace the nodes run in (``/rig_a``, ``rig_a`` or ``/``).

    Returns
    -------
    dict
        A new tree; the parameter dicts are copies.
    """
    ns = '/' + '/'.join(p for p in namespace.split('/') if p)
    if ns == '/':
        return {node: dict(params) for node, params in tree.items()}
    return {node if node == WILDCARD else f'{ns}/{node}': dict(params)
            for node, params in tree.items()}


def apply_overrides(tree: Dict[str, dict], overrides: Iterable[str]) -> Dict[str, dict]:
    """Return a copy of ``tree`` with ``NODE.PARAM=VALUE`` overrides applied.

    Parameters
    ----------
    tree : dict
        {node_key: {param: value}}, as :func:`load_parameter_file` returns.
    overrides : iterable of str
        ``NODE.PARAM=VALUE`` items, in order (a later one wins); VALUE is parsed as YAML
        with :func:`read_yaml`, NODE may be ``/**``.

    Returns
    -------
    dict
        The new tree; ``tree`` is not changed.

    Raises
    ------
    ParameterFileError
        For an item not of the form NODE.PARAM=VALUE or a VALUE that is not YAML.
    """
    result = {node: dict(params) for node, params in tree.items()}
    for item in overrides:
        target, sep, text = item.partition('=')
        head, slash, tail = target.rpartition('/')      # a node name holds no '.'; a
        name, dot, param = tail.partition('.')          # parameter may: pid.kp
        node = head + slash + name
        shown = item if len(item) <= 80 else item[:77] + '...'
        if not sep or not dot or not node or not param:
            raise ParameterFileError(f"--set '{shown}': expected NODE.PARAM=VALUE, e.g. "
                                     'fuzzy_fl_controller.mode=fl')
        try:
            value = read_yaml(text)
        except yaml.YAMLError as exc:
            raise ParameterFileError(f"--set '{shown}': VALUE is not valid YAML: {exc}") \
                from None
        result.setdefault(_node_key(node), {})[param] = value
    return result


def node_parameters(tree: Mapping[str, dict], node: str) -> dict:
    """Return the parameters that apply to ``node``: ``/**``, overridden by the node's entry.

    Parameters
    ----------
    tree : mapping
        {node_key: {param: value}}.
    node : str
        The node key (without a leading '/').

    Returns
    -------
    dict
        A new dict of the node's parameters.
    """
    merged = dict(tree.get(WILDCARD, {}))
    merged.update(tree.get(node, {}))
    return merged


def to_parameter_yaml(params_by_node: Mapping[str, Mapping]) -> str:
    """Render {node: params} as the text of a ROS 2 parameter file.

    Parameters
    ----------
    params_by_node : mapping
        {node_key: {param: value}}, written in this order.

    Returns
    -------
    str
        YAML of ``node: {ros__parameters: {...}}`` entries.
    """
    doc = {node: {'ros__parameters': dict(params)} for node, params in params_by_node.items()}
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def add_parameter_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options ``--params FILE`` and repeated ``--set NODE.PARAM=VALUE``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser; the values arrive as ``params`` and ``overrides`` (a list).
    """
    parser.add_argument('--params', metavar='FILE',
                        help='ROS 2 parameter YAML (default: the built-in paper case)')
    parser.add_argument('--set', metavar='NODE.PARAM=VALUE', action='append', default=[],
                        dest='overrides', help='override one parameter (repeatable)')


def packaged_parameter_file(package: str, name: str = 'paper.yaml') -> str:
    """Return the path of the parameter file ``name`` that ``package`` installs.

    Found through the ament index (``share/<package>/config``), as ``ros2 launch`` finds it,
    so the installed tools work outside the checkout.

    Parameters
    ----------
    package : str
        The ROS package.
    name : str
        File name in the package's ``config/``; ``paper.yaml`` is the paper's case.

    Returns
    -------
    str
        The path (which need not exist).
    """
    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory(package), 'config', name)
