"""Parameters of the controller node: the control law's plus timing and safety (pure data)."""

from fuzzy_fl_controller.control_law import CONTROLLER_PARAMS
from truss_plant.node_parameters import TIMING_PARAMS

CONTROLLER_NODE_PARAMS = CONTROLLER_PARAMS + [
    spec for spec in TIMING_PARAMS if spec.name not in {s.name for s in CONTROLLER_PARAMS}]
