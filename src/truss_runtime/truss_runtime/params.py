"""Declarative parameter specifications shared by the core, the nodes and the docs.

One :class:`ParamSpec` per ROS parameter holds its name, type, default, description and
accepted range. The core validates values with it, the nodes build their
``ParameterDescriptor`` from it, and the parameter tables of docs/parameters.md are generated
from it, so the three can never disagree. Nothing here imports rclpy.
"""

from dataclasses import dataclass
import math
import reprlib
from typing import Any, Callable, Iterable, Mapping, Optional, Sequence

DOUBLE = 'double'
DOUBLE_ARRAY = 'double[]'
STRING_ARRAY = 'string[]'
INTEGER = 'integer'
STRING = 'string'
BOOL = 'bool'
INT64 = (-2**63, 2**63 - 1)     # the range of a ROS integer parameter

_VALUE_REPR = reprlib.Repr()    # a value in a message: a huge array or string shortened
_VALUE_REPR.maxlist = _VALUE_REPR.maxtuple = _VALUE_REPR.maxdict = 8
_VALUE_REPR.maxstring = _VALUE_REPR.maxother = 80
_VALUE_REPR.maxlevel = 3


class ParameterError(ValueError):
    """A parameter value that is not accepted; the message names parameter, value and range.

    Parameters
    ----------
    name : str
        The parameter.
    value : Any
        The value given (shortened in the message: a huge array shows its first elements).
    accepted : str
        What the parameter accepts (:meth:`ParamSpec.accepted`) or why the value is refused.
    """

    def __init__(self, name: str, value: Any, accepted: str):
        super().__init__(f"parameter '{name}' = {_VALUE_REPR.repr(value)} is invalid: "
                         f'{accepted}')
        self.name = name
        self.value = value
        self.accepted = accepted


@dataclass(frozen=True)
class ParamSpec:
    """Specification of one parameter.

    ``minimum``/``maximum`` bound a number or every element of an array; ``exclusive_minimum``
    makes the lower bound strict. ``length`` fixes an array's length. ``choices`` lists the
    accepted strings. ``check`` is an extra predicate with ``check_text`` describing it.
    ``read_only`` marks parameters whose change mid-run is unsafe. ``symbol`` is the paper's
    symbol of the parameter, for the docs tables.
    """

    name: str
    type: str
    default: Any
    description: str
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    exclusive_minimum: bool = False
    length: Optional[int] = None
    min_length: Optional[int] = None
    choices: Optional[Sequence[str]] = None
    check: Optional[Callable[[Any], bool]] = None
    check_text: str = ''
    read_only: bool = False
    symbol: str = ''

    def accepted(self) -> str:
        """Return a human-readable description of the accepted values.

        Returns
        -------
        str
            Type, length, bounds and extra check, e.g. ``'a finite double, >= 0'``.
        """
        parts = []
        if self.choices is not None:
            parts.append('one of ' + ', '.join(repr(c) for c in self.choices))
        else:
            parts.append('an array of finite numbers' if self.type == DOUBLE_ARRAY
                         else 'an array of strings' if self.type == STRING_ARRAY
                         else f'a finite {self.type}' if self.type in (DOUBLE, INTEGER)
                         else f'a {self.type}')
        if self.length is not None:
            parts.append(f'of length {self.length}')
        if self.min_length is not None:
            parts.append(f'of length >= {self.min_length}')
        def number(bound: float) -> str:
            return str(int(bound)) if self.type == INTEGER else f'{bound:g}'

        lo = hi = None
        if self.minimum is not None:
            lo = f"{'>' if self.exclusive_minimum else '>='} {number(self.minimum)}"
        if self.maximum is not None:
            hi = f'<= {number(self.maximum)}'
        bounds = ' and '.join(b for b in (lo, hi) if b)
        if bounds:
            parts.append(('with every element ' if self.type == DOUBLE_ARRAY else '') + bounds)
        if self.check_text:
            parts.append(self.check_text)
        return ', '.join(parts)

    def coerce(self, value: Any) -> Any:
        """Return ``value`` converted to this parameter's type and checked.

        Parameters
        ----------
        value : Any
            The value as given (a parameter file, a ROS parameter, a dict). Integers are
            accepted for a double (one too large for a double is refused); booleans are never
            numbers; an integer must fit ROS's 64 bits; an array is a sequence (a list, a
            tuple, an ``array.array``), never a map or a set.

        Returns
        -------
        Any
            A float, int, str, bool or list of them, per ``type``.

        Raises
        ------
        ParameterError
            If the value is of the wrong type or not accepted (:meth:`accepted`).
        """
        try:
            result = self._coerce(value)
        except (TypeError, ValueError, OverflowError) as exc:
            hint = ''
            if self.type == STRING and isinstance(value, bool):
                hint = " (YAML reads unquoted off/on/yes/no as booleans: write 'off')"
            elif isinstance(exc, OverflowError):
                hint = (' (a ROS integer has 64 bits)' if self.type == INTEGER
                        else ' (too large for a double)')
            raise ParameterError(self.name, value, self.accepted() + hint) from None
        self._check_range(result, value)
        return result

    def _coerce(self, value: Any) -> Any:
        if self.type == DOUBLE:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError
            return float(value)
        if self.type == INTEGER:
            if isinstance(value, bool) or not isinstance(value, int):
                raise TypeError
            if not INT64[0] <= value <= INT64[1]:
                raise OverflowError
            return int(value)
        if self.type == STRING:
            if not isinstance(value, str):
                raise TypeError
            return value
        if self.type == BOOL:
            if not isinstance(value, bool):
                raise TypeError
            return value
        if self.type == STRING_ARRAY:
            if isinstance(value, (str, bytes, Mapping, set)) or not isinstance(value, Iterable):
                raise TypeError
            items = list(value)
            if not all(isinstance(v, str) for v in items):
                raise TypeError
            return items
        if self.type == DOUBLE_ARRAY:
            if isinstance(value, (str, bytes, Mapping, set)) or not isinstance(value, Iterable):
                raise TypeError
            items = list(value)
            if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in items):
                raise TypeError
            return [float(v) for v in items]
        raise ValueError(f'unknown parameter type {self.type}')

    def out_of_range(self, value):
        """Return whether a number is not finite or outside [minimum, maximum].

        Plain comparisons, so that one definition serves floats and numpy arrays: the single
        range check of the nodes, the parameter files and the batch engine.

        Parameters
        ----------
        value : float or ndarray
            The number(s) to check.

        Returns
        -------
        bool or ndarray of bool
            True where out of range (an element-wise mask for an array).
        """
        bad = (value != value) | (value == math.inf) | (value == -math.inf)
        if self.minimum is not None:
            bad = bad | (value < self.minimum)
            if self.exclusive_minimum:
                bad = bad | (value == self.minimum)
        if self.maximum is not None:
            bad = bad | (value > self.maximum)
        return bad

    def _check_range(self, result: Any, original: Any) -> None:
        def fail():
            raise ParameterError(self.name, original, self.accepted())

        if self.choices is not None and result not in self.choices:
            fail()
        numbers = result if self.type == DOUBLE_ARRAY else (
            [result] if self.type in (DOUBLE, INTEGER) else [])
        if any(self.out_of_range(v) for v in numbers):
            fail()
        if self.length is not None and len(result) != self.length:
            fail()
        if self.min_length is not None and len(result) < self.min_length:
            fail()
        if self.check is not None and not self.check(result):
            fail()


def validate(specs: Sequence[ParamSpec], values: Mapping[str, Any],
             owner: str = 'node') -> dict:
    """Validate ``values`` against ``specs``, filling defaults and rejecting unknown names.

    Parameters
    ----------
    specs : sequence of ParamSpec
        The parameters of the owner.
    values : mapping
        Values by parameter name; a subset of ``specs``.
    owner : str
        Node or component named in the error.

    Returns
    -------
    dict
        A new dict with every specified parameter, coerced to its type (:meth:`ParamSpec.coerce`).

    Raises
    ------
    ParameterError
        For an unknown name, or a value of the wrong type or out of range.
    """
    by_name = {spec.name: spec for spec in specs}
    unknown = sorted(set(values) - set(by_name), key=str)    # a YAML key may be a number
    if unknown:
        raise ParameterError(str(unknown[0]), values[unknown[0]],
                             f'not a parameter of {owner}; known: ' + ', '.join(sorted(by_name)))
    return {spec.name: spec.coerce(values.get(spec.name, spec.default)) for spec in specs}


def pick(specs: Sequence[ParamSpec], values: Mapping[str, Any]) -> dict:
    """Return the entries of ``values`` that ``specs`` name.

    Parameters
    ----------
    specs : sequence of ParamSpec
        The parameters wanted.
    values : mapping
        Values by parameter name (may name others too).

    Returns
    -------
    dict
        A new dict of the entries of ``values`` whose name is one of ``specs``.
    """
    names = {spec.name for spec in specs}
    return {k: v for k, v in values.items() if k in names}


def strictly_increasing(values: Sequence[float]) -> bool:
    """Return whether every element is larger than the one before it.

    Parameters
    ----------
    values : sequence of float
        The numbers, in order.

    Returns
    -------
    bool
        True also for fewer than two elements.
    """
    return all(a < b for a, b in zip(values, values[1:]))
