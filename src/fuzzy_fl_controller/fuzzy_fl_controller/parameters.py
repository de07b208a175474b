"""Parameters of the controller node: the control law's, timing, safety (pure data)."""

from typing import List

from fuzzy_fl_controller.core.controller import controller_params
from fuzzy_fl_controller.core.safety import SAFETY_PARAMS
from truss_runtime.params import INTEGER, ParamSpec
from truss_runtime.status import STATUS_FILE
from truss_runtime.timing import AUTOSTART, THREAD_PRIORITY, TIMING_PARAMS

CONTROLLER_NODE = 'fuzzy_fl_controller'     # the node name of controller_node

CONTROLLER_NODE_ONLY_PARAMS = [
    ParamSpec('expected_subscribers', INTEGER, 1, 'Lockstep: matched subscribers of the '
              'command topic (the plant, recorders) to wait for before answering a request, '
              'so that nobody misses the first commands; the status topic must have one '
              'fewer (everyone but the plant).', minimum=0, maximum=100, read_only=True),
    THREAD_PRIORITY,
    AUTOSTART,
    STATUS_FILE,
]



def controller_node_params(builtin_only: bool = False) -> List[ParamSpec]:
    """Return the node's parameters: the controller's (every registered law's), timing, safety.

    Parameters
    ----------
    builtin_only : bool
        Only the built-in laws' parameters (the docs tables); else the plugins' too.
    """
    law = controller_params(builtin_only)
    names = {s.name for s in law}
    return (law + [spec for spec in TIMING_PARAMS if spec.name not in names]
            + SAFETY_PARAMS + CONTROLLER_NODE_ONLY_PARAMS)
