"""Control laws behind one interface (:class:`ControlLaw`), built in or loaded as plugins."""

from fuzzy_fl_controller.core.laws.interface import ControlLaw, LawStep
from fuzzy_fl_controller.core.laws.registry import (
    BUILTIN,
    ENTRY_POINT_GROUP,
    PluginError,
    law_class,
    law_param_specs,
    names,
    registered,
)

__all__ = ['BUILTIN', 'ENTRY_POINT_GROUP', 'ControlLaw', 'LawStep', 'PluginError', 'law_class',
           'law_param_specs', 'names', 'registered']
