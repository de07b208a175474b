"""Parameters of the controller node: the control law's, timing, safety (pure data)."""

from fuzzy_fl_controller.core.control_law import CONTROLLER_PARAMS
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

CONTROLLER_NODE_PARAMS = CONTROLLER_PARAMS + [
    spec for spec in TIMING_PARAMS if spec.name not in {s.name for s in CONTROLLER_PARAMS}
] + SAFETY_PARAMS + CONTROLLER_NODE_ONLY_PARAMS
