"""The registered control laws: the built-in ones and the plugins of an entry-point group.

A third-party package registers a law class under a name in the entry-point group
``fuzzy_fl_controller.control_laws`` (the Python counterpart of pluginlib)::

    [project.entry-points."fuzzy_fl_controller.control_laws"]
    my_law = my_package.my_module:MyLaw

and ``mode: my_law`` selects it (docs/control_laws.md). The registry loads every plugin on
first use; a plugin that fails to import, or that is not a valid law, is refused with
:class:`PluginError`, so a controller never starts with part of its laws. Like a bad
parameter (``ParameterError``) it is a ``ValueError``: every command answers it with one
error line and exit code 2 before it starts anything, the controller node with a
``StartupError``. Nothing here imports rclpy.
"""

from dataclasses import replace
import functools
from importlib import metadata
import re
from types import MappingProxyType
from typing import Dict, List, Mapping, Tuple, Type

from fuzzy_fl_controller.core.laws.interface import ControlLaw
from fuzzy_fl_controller.core.laws.paper import (
    AdaptiveFuzzyFL,
    FeedbackLinearization,
    FuzzyFL,
    Off,
)
from fuzzy_fl_controller.core.laws.peers import FuzzySlidingMode, Pid, SlidingMode
from truss_runtime.params import ParameterError, ParamSpec

ENTRY_POINT_GROUP = 'fuzzy_fl_controller.control_laws'

BUILTIN: Dict[str, Type[ControlLaw]] = {
    'off': Off,
    'fl': FeedbackLinearization,
    'fuzzy': FuzzyFL,
    'adaptive': AdaptiveFuzzyFL,
    'smc': SlidingMode,
    'pid': Pid,
    'fuzzy_smc': FuzzySlidingMode,
}

_NAME = re.compile(r'[a-z][a-z0-9_]*\Z')     # a ROS parameter name token


class PluginError(ValueError):
    """A control-law plugin that cannot be used: the message names it, its entry point and why.

    A ``ValueError``, as ``ParameterError`` and ``ParameterFileError`` are: the commands
    refuse all three alike (exit code 2, nothing started).
    """


def check_law(name: str, cls, origin: str) -> None:
    """Raise PluginError unless ``cls`` is a usable law class registered as ``name``."""
    if not _NAME.match(name):
        raise PluginError(f"control law '{name}' ({origin}): the name must be lower case "
                          'letters, digits and _ and start with a letter (it prefixes the '
                          "law's parameters)")
    if not (isinstance(cls, type) and issubclass(cls, ControlLaw)):
        raise PluginError(f"control law '{name}' ({origin}): {cls!r} is not a subclass of "
                          'fuzzy_fl_controller.core.laws.ControlLaw')
    if cls.step is ControlLaw.step:
        raise PluginError(f"control law '{name}' ({origin}): {cls.__name__} has no step()")
    if isinstance(cls.PARAMS, (str, bytes)) or not isinstance(cls.PARAMS, (list, tuple)):
        raise PluginError(f"control law '{name}' ({origin}): PARAMS must be a list or tuple "
                          f'of ParamSpecs, not {cls.PARAMS!r}')
    for spec in cls.PARAMS:
        if not isinstance(spec, ParamSpec) or not _NAME.match(spec.name):
            raise PluginError(f"control law '{name}' ({origin}): PARAMS must be ParamSpecs "
                              f'with plain lower-case names, not {spec!r}')
    names = [spec.name for spec in cls.PARAMS]
    if len(set(names)) != len(names):
        raise PluginError(f"control law '{name}' ({origin}): PARAMS names a parameter twice: "
                          + ', '.join(sorted({n for n in names if names.count(n) > 1})))
    if isinstance(cls.TERMS, (str, bytes)) or not all(isinstance(t, str) for t in cls.TERMS):
        raise PluginError(f"control law '{name}' ({origin}): TERMS must be a list or tuple "
                          f'of names, not {cls.TERMS!r}')
    if cls.KERNEL is not None and BUILTIN.get(name) is not cls:
        raise PluginError(f"control law '{name}' ({origin}): KERNEL is for the built-in laws "
                          '(their branch of the compiled kernel); a plugin sets KERNEL = None '
                          '(a subclass of a built-in law too) and runs through step()')


@functools.lru_cache(maxsize=None)
def registered() -> Mapping[str, Type[ControlLaw]]:
    """Return {name: law class} (read-only): the built-in laws, then the plugins by name.

    Raises
    ------
    PluginError
        For a plugin that raises at import, is not a law, or takes a built-in's name.
    """
    laws = dict(BUILTIN)
    for ep in sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        dist = getattr(ep, 'dist', None)
        origin = f'entry point {ep.value}' + (f' of {dist.name}' if dist is not None else '')
        if ep.name in laws:
            raise PluginError(f"control law '{ep.name}' ({origin}): the name is taken by "
                              f'{laws[ep.name].__module__}.{laws[ep.name].__name__}')
        try:
            cls = ep.load()
        except Exception as exc:
            raise PluginError(f"control law plugin '{ep.name}' ({origin}) failed to import: "
                              f'{type(exc).__name__}: {exc}') from exc
        check_law(ep.name, cls, origin)
        laws[ep.name] = cls
    return MappingProxyType(laws)


def names() -> Tuple[str, ...]:
    """Return the registered law names: the built-in ones first, in their fixed order.

    A law's index in this tuple is its code in the batch engine's tables.
    """
    return tuple(registered())


def law_class(name: str) -> Type[ControlLaw]:
    """Return the law registered as ``name``.

    Raises
    ------
    ParameterError
        For a name that is not registered, listing those that are.
    """
    laws = registered()
    if name not in laws:
        raise ParameterError('mode', name, 'not a registered control law; registered: '
                             + ', '.join(laws))
    return laws[name]


def law_param_specs(builtin_only: bool = False) -> List[ParamSpec]:
    """Return every law's parameters, each named ``LAW.PARAM`` (``smc.switching_gain``).

    Parameters
    ----------
    builtin_only : bool
        Only the built-in laws' (for the docs tables, the same on every machine).
    """
    laws = BUILTIN if builtin_only else registered()
    return [replace(spec, name=f'{name}.{spec.name}')
            for name, cls in laws.items() for spec in cls.PARAMS]


def own_values(name: str, values) -> dict:
    """Return the values of law ``name``'s parameters from ``LAW.PARAM`` keys, unprefixed."""
    prefix = name + '.'
    return {k[len(prefix):]: v for k, v in values.items() if k.startswith(prefix)}
