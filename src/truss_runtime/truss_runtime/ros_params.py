"""Parameter glue between the ``ParamSpec`` lists and rclpy: descriptors, declaration with
validation, run-time changes (the specs are the single source of every parameter)."""

from typing import Any, Callable, Optional, Sequence

from rcl_interfaces.msg import (IntegerRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
from rclpy.node import Node

from truss_runtime.spin import StartupError
from truss_runtime.params import (BOOL, DOUBLE, DOUBLE_ARRAY, INTEGER, STRING, STRING_ARRAY,
                                    ParamSpec, validate)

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
    """
    return name in _ROS_OWN_PARAMETERS or name.startswith('qos_overrides.')


def descriptor(spec: ParamSpec, read_only: Optional[bool] = None) -> ParameterDescriptor:
    """ParameterDescriptor for ``spec``: description, accepted values, range, read-only.

    Parameters are declared with ``dynamic_typing`` so that ``1000`` in a YAML file is
    accepted for a double; the type and every bound are then enforced by the spec.
    ``read_only`` overrides the spec's (a lifecycle node refuses such a change itself while
    it is configured, and accepts it while unconfigured).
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

    Unknown parameters in the node's parameter file or ``-p`` overrides, invalid values, and
    a failing ``check(values)`` raise :class:`StartupError` naming parameter, value and the
    accepted range: the node stops before it publishes anything. With ``start_only`` (a
    lifecycle node) only those names are declared read-only; the spec's other read-only
    parameters are declared writable, for the node to refuse while configured.
    """
    known = {spec.name for spec in specs}
    unknown = sorted(name for name in node._parameter_overrides  # the node's --params-file
                     if name not in known and not is_ros_own(name))
    if unknown:
        raise StartupError(f"unknown parameter '{unknown[0]}' for node {node.get_name()}; "
                           'known: ' + ', '.join(sorted(known)))
    for spec in specs:
        node.declare_parameter(spec.name, spec.default, descriptor(
            spec, None if start_only is None else spec.name in start_only))
    return validated_values(node, specs, check)


def validated_values(node: Node, specs: Sequence[ParamSpec],
                     check: Optional[Callable[[dict], Any]] = None) -> dict:
    """The current values of ``specs`` on ``node``, validated (StartupError if not)."""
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

    ``check(values)`` receives the merged parameter dict and raises ValueError to reject the
    change (the reason is returned to the caller of set_parameters); ``apply(changes)`` is
    called after rclpy has stored the new values.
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
