"""Parameter glue between the ``ParamSpec`` lists and rclpy.

Descriptors, declaration with validation, run-time changes, and the warning for a ``-p``
value that a parameter file overrules; the specs are the single source of every parameter.
"""

import sys
from typing import Any, Callable, List, Mapping, NamedTuple, Optional, Sequence, Union

from rcl_interfaces.msg import (
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
import yaml

from truss_runtime.param_files import WILDCARD, ParameterFileError, load_parameter_file, read_yaml
from truss_runtime.params import (
    BOOL,
    DOUBLE,
    DOUBLE_ARRAY,
    INTEGER,
    STRING,
    STRING_ARRAY,
    ParamSpec,
    validate,
)
from truss_runtime.spin import StartupError

_ROS_TYPES = {DOUBLE: ParameterType.PARAMETER_DOUBLE,
              DOUBLE_ARRAY: ParameterType.PARAMETER_DOUBLE_ARRAY,
              INTEGER: ParameterType.PARAMETER_INTEGER,
              STRING: ParameterType.PARAMETER_STRING,
              STRING_ARRAY: ParameterType.PARAMETER_STRING_ARRAY,
              BOOL: ParameterType.PARAMETER_BOOL}

# parameters every rclpy node has, or that rclpy reads itself
_ROS_OWN_PARAMETERS = ('use_sim_time', 'start_type_description_service')


def is_ros_own(name: str) -> bool:
    """Return True for a parameter of ROS itself (``use_sim_time``, ``qos_overrides.*``).

    Every rclpy node has them (or rclpy reads them); they are not among a node's specs.

    Parameters
    ----------
    name : str
        A parameter name.

    Returns
    -------
    bool
        Whether ROS, not the node's specs, owns the parameter.
    """
    return name in _ROS_OWN_PARAMETERS or name.startswith('qos_overrides.')


def descriptor(spec: ParamSpec, read_only: Optional[bool] = None) -> ParameterDescriptor:
    """Build the ParameterDescriptor of ``spec``: description, accepted values, range.

    Parameters are declared with ``dynamic_typing`` so that ``1000`` in a YAML file is
    accepted for a double; the type and every bound are then enforced by the spec.

    Parameters
    ----------
    spec : ParamSpec
        The parameter.
    read_only : bool, optional
        Overrides the spec's ``read_only`` (a lifecycle node refuses such a change itself
        while it is configured, and accepts it while unconfigured).

    Returns
    -------
    rcl_interfaces.msg.ParameterDescriptor
        With an ``integer_range`` for an integer bounded on both sides.
    """
    d = ParameterDescriptor(name=spec.name, type=_ROS_TYPES[spec.type],
                            description=spec.description,
                            additional_constraints=spec.accepted(),
                            read_only=spec.read_only if read_only is None else read_only,
                            dynamic_typing=True)
    if spec.type == INTEGER and spec.minimum is not None and spec.maximum is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.minimum),
                                        to_value=int(spec.maximum), step=1)]
    return d


def declare_validated(node: Node, specs: Sequence[ParamSpec],
                      check: Optional[Callable[[dict], Any]] = None,
                      start_only: Optional[Sequence[str]] = None) -> dict:
    """Declare ``specs`` on ``node`` from its overrides and return the validated values.

    A ``-p`` value of the process's command line that a parameter file overrules is logged
    as a warning (:func:`shadowed_parameters`).

    Parameters
    ----------
    node : rclpy.node.Node
        The node, with the overrides rcl resolved for it.
    specs : sequence of ParamSpec
        Its parameters.
    check : callable, optional
        ``check(values)`` raises ValueError for values that are not valid together.
    start_only : sequence of str, optional
        For a lifecycle node: only these names are declared read-only; the spec's other
        read-only parameters are declared writable, for the node to refuse while
        configured. None declares each as its spec says.

    Returns
    -------
    dict
        The values of ``specs``, coerced and validated.

    Raises
    ------
    StartupError
        For an unknown parameter in the node's parameter file or ``-p`` overrides, an
        invalid value or a failing ``check``, naming parameter, value and accepted range:
        the node stops before it publishes anything.
    """
    known = {spec.name for spec in specs}
    unknown = sorted(name for name in node._parameter_overrides  # the node's --params-file
                     if name not in known and not is_ros_own(name))
    if unknown:
        raise StartupError(f"unknown parameter '{unknown[0]}' for node {node.get_name()}; "
                           'known: ' + ', '.join(sorted(known)))
    overrides = {name: p.value for name, p in node._parameter_overrides.items()}
    for warning in shadowed_parameters(sys.argv, node.get_fully_qualified_name(), overrides):
        node.get_logger().warning(warning)
    for spec in specs:
        node.declare_parameter(spec.name, spec.default, descriptor(
            spec, None if start_only is None else spec.name in start_only))
    return validated_values(node, specs, check)


def validated_values(node: Node, specs: Sequence[ParamSpec],
                     check: Optional[Callable[[dict], Any]] = None) -> dict:
    """Return the current values of ``specs`` on ``node``, validated.

    Parameters
    ----------
    node : rclpy.node.Node
        The node the parameters are declared on.
    specs : sequence of ParamSpec
        The parameters to read.
    check : callable, optional
        ``check(values)`` raises ValueError for values that are not valid together.

    Returns
    -------
    dict
        The values, coerced to their types.

    Raises
    ------
    StartupError
        For an invalid value or a failing ``check``, with the reason.
    """
    values = {spec.name: node.get_parameter(spec.name).value for spec in specs}
    try:
        result = validate(specs, values, owner=node.get_name())
        if check is not None:
            check(result)
    except ValueError as exc:
        raise StartupError(str(exc)) from None
    return result


def on_parameter_change(node: Node, specs: Sequence[ParamSpec], current: Callable[[], dict],
                        check: Callable[[dict], Any], apply: Callable[[dict], None]) -> None:
    """Validate run-time parameter changes with ``check`` and ``apply`` them once set.

    Parameters
    ----------
    node : rclpy.node.Node
        The node whose parameter callbacks are added.
    specs : sequence of ParamSpec
        Its parameters; a change is coerced by its spec before ``check`` sees it.
    current : callable
        Returns the node's current values (a dict), into which a change is merged.
    check : callable
        ``check(values)`` receives the merged dict and raises ValueError to reject the
        change; the reason is returned to the caller of set_parameters.
    apply : callable
        ``apply(changes)`` is called with the changed values after rclpy stored them.
    """
    by_name = {spec.name: spec for spec in specs}

    def validate_change(parameters) -> SetParametersResult:
        merged = dict(current())
        try:
            for p in parameters:
                if p.name in by_name:
                    merged[p.name] = by_name[p.name].coerce(p.value)
            check(merged)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def apply_change(parameters) -> None:
        changes = {p.name: by_name[p.name].coerce(p.value)
                   for p in parameters if p.name in by_name}
        if changes:
            apply(changes)
            node.get_logger().info('parameters changed: ' + ', '.join(
                f'{k}={v!r}' for k, v in changes.items()))

    node.add_on_set_parameters_callback(validate_change)
    node.add_post_set_parameters_callback(apply_change)


# ROS arguments (rcl) that take a value, other than -p and --params-file
_ROS_OPTIONS_WITH_VALUE = ('-r', '--remap', '-e', '--enclave', '--log-level',
                           '--log-config-file', '--log-file-name')


class ParamRule(NamedTuple):
    """One ``-p [NODE:]NAME:=VALUE`` of a command line (``node`` None: every node)."""

    node: Optional[str]
    name: str
    text: str


def ros_parameter_arguments(argv: Sequence[str]) -> List[Union[ParamRule, str]]:
    """List the ``-p`` rules and ``--params-file`` paths of ``argv``, in command-line order.

    Only the ROS argument sections count (from ``--ros-args`` to ``--`` or the end), as rcl
    reads them.

    Parameters
    ----------
    argv : sequence of str
        A process's command line.

    Returns
    -------
    list
        A :class:`ParamRule` per rule, a parameter file's path (a ``str``) per file.
    """
    found: List[Union[ParamRule, str]] = []
    inside = False
    tokens = iter(argv)
    for token in tokens:
        if token == '--ros-args':
            inside = True
        elif not inside:
            continue
        elif token == '--':
            inside = False
        elif token in ('-p', '--param'):
            target, sep, text = next(tokens, '').partition(':=')
            node, colon, name = target.rpartition(':')
            if sep and name:
                found.append(ParamRule(node if colon else None, name, text))
        elif token == '--params-file':
            found.append(next(tokens, ''))
        elif token in _ROS_OPTIONS_WITH_VALUE:
            next(tokens, None)
    return found


def node_key_matches(key: str, fully_qualified_name: str) -> bool:
    """Tell whether the node key ``key`` of a parameter file (or ``-p NODE:``) names a node.

    rcl's rules: ``/**`` every node, ``*`` one name token, ``**`` any number of them; a key
    without wildcards names the node in the root namespace (``truss_plant`` is
    ``/truss_plant``, not ``/rig_a/truss_plant``).

    Parameters
    ----------
    key : str
        The node key, with or without a leading '/'.
    fully_qualified_name : str
        The node's name with its namespace (``/rig_a/truss_plant``).

    Returns
    -------
    bool
        Whether rcl applies the key's parameters to that node.
    """
    pattern = ['**'] if key == WILDCARD else key.strip('/').split('/')
    name = fully_qualified_name.strip('/').split('/')

    def match(p: int, n: int) -> bool:
        if p == len(pattern):
            return n == len(name)
        if pattern[p] == '**':
            return any(match(p + 1, k) for k in range(n, len(name) + 1))
        return n < len(name) and pattern[p] in ('*', name[n]) and match(p + 1, n + 1)
    return match(0, 0)


def _comparable(value: Any) -> Any:
    return value if isinstance(value, (str, bytes)) or not hasattr(value, '__iter__') \
        else list(value)


def shadowed_parameters(argv: Sequence[str], fully_qualified_name: str,
                        overrides: Mapping[str, Any]) -> List[str]:
    """Return one warning per ``-p`` value of ``argv`` that the node does not get.

    By ROS 2's precedence a node's own entry in a parameter file (``truss_plant:``) wins
    over ``-p`` (a ``/**`` value), and a parameter file given after ``-p`` wins over it too:
    ``--params-file config/paper.yaml -p mode:=off`` still runs ``mode: fuzzy``. A warning
    names the ``-p`` value, the file that overrules it and the value the node uses.

    Parameters
    ----------
    argv
        The process's command line (``sys.argv``, which ``rclpy.init`` reads when given no
        arguments, as the nodes' ``main`` does).
    fully_qualified_name
        The node's name with its namespace, e.g. ``/rig_a/truss_plant``.
    overrides
        The values rcl resolved for the node, ``{name: value}``.

    Returns
    -------
    list of str
        The warnings, empty when every ``-p`` value applies.
    """
    arguments = ros_parameter_arguments(argv)
    wanted = {}                 # name -> the rule the user meant: a node's own over /**
    for item in arguments:
        if isinstance(item, ParamRule) and (
                item.node is None or node_key_matches(item.node, fully_qualified_name)):
            if item.node is not None or wanted.get(item.name, item).node is None:
                wanted[item.name] = item
    warnings = []
    for name, rule in wanted.items():
        try:
            given = read_yaml(rule.text)
        except yaml.YAMLError:
            continue
        if name not in overrides or _comparable(overrides[name]) == _comparable(given):
            continue
        setters = []
        for path in (item for item in arguments if isinstance(item, str)):
            try:
                tree = load_parameter_file(path)
            except ParameterFileError:
                continue
            setters += [(path, key) for key, params in tree.items()
                        if name in params and node_key_matches(key, fully_qualified_name)]
        if not setters:
            continue
        path, key = setters[-1]
        node = fully_qualified_name.rsplit('/', 1)[-1]
        warnings.append(
            f"-p {name}:={rule.text} is ignored: {path} sets {name} for '{key}', which wins "
            f'over -p; the node uses {name} = {overrides[name]!r}. To override it, give a '
            f'second --params-file after {path} (or, to the scripts, --set {node}.{name}=...)')
    return warnings
