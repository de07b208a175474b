"""Parameters of the plant-side nodes beyond the physical model: handshake, safety, adapter.

Pure data (no rclpy): the offline tools validate a parameter file with the same lists the
nodes declare. The timing parameters both loop nodes share are in :mod:`truss_runtime.timing`.
"""

from truss_plant.core.model import PLANT_PARAMS
from truss_plant.hardware.adapter import ADAPTER_PARAMS
from truss_plant.hardware.udp_params import UDP_PARAMS
from truss_runtime.params import BOOL, DOUBLE, INTEGER, STRING, ParamSpec
from truss_runtime.status import STATUS_FILE
from truss_runtime.timing import AUTOSTART, THREAD_PRIORITY, TIMING_PARAMS

PLANT_NODE = 'truss_plant'             # the node name of plant_node and driver_node

ACK_TIMEOUT_DEFAULT = 1.0        # s: the plant's ack_timeout (the bench replica's too)

PLANT_NODE_ONLY_PARAMS = [
    ParamSpec('periods', DOUBLE, 0.0, 'Forcing periods 2 pi/Omega to simulate, then stop '
              'stepping (0: run until shut down).', minimum=0.0, read_only=True),
    ParamSpec('shutdown_when_done', BOOL, False, 'Exit (code 0) once the configured periods '
              'are simulated, instead of idling until shut down.', read_only=True),
    ParamSpec('lockstep_timeout', DOUBLE, 1.0, 'Lockstep: wall seconds to wait for the command '
              'answering a control instant; then the step counts as timed out and the plant '
              'goes on with safe_force.', minimum=0.0, exclusive_minimum=True),
    ParamSpec('command_timeout', DOUBLE, 0.25, 'Realtime: wall seconds without a valid '
              'command after which the plant applies safe_force, until commands return.',
              minimum=0.0, exclusive_minimum=True),
    ParamSpec('safe_force', DOUBLE, 0.0, 'Force applied when no valid command is available '
              '(lockstep timeout, realtime command_timeout, before the first command).',
              minimum=-1e3, maximum=1e3),
    ParamSpec('command_limit', DOUBLE, 100.0, 'Commands with |force| above this are rejected '
              '(counted as invalid), so a bad message cannot make the state non-finite; keep '
              "the controller's force_limit below it.", minimum=0.0, exclusive_minimum=True),
    ParamSpec('expected_subscribers', INTEGER, 1, 'Both time modes: at activation the plant '
              'waits until this many subscribers of the state topic (controller, recorder, '
              '...) and, if it is above 0, a publisher of the command topic are matched, then '
              '0.2 s more, before its first step; 0: it steps at once.',
              minimum=0, maximum=100, read_only=True),
    ParamSpec('ack_timeout', DOUBLE, ACK_TIMEOUT_DEFAULT, 'With shutdown_when_done, before '
              'the process exits: wall seconds to wait until every subscriber has '
              "acknowledged the last states (the publisher's wait_for_all_acked; readers "
              "acknowledge on the writer's heartbeat, every 50 ms with "
              'config/fastdds_profiles.xml, 3 s without), so that a slow reader such as a '
              'recorder still gets them; 0: exit at once.', minimum=0.0),
    ParamSpec('publish_clock', BOOL, True, 'Publish /clock (simulation time) with the state of '
              'every control instant.',
              read_only=True),
    THREAD_PRIORITY,
    AUTOSTART,
    STATUS_FILE,
]

PLANT_NODE_PARAMS = PLANT_PARAMS + TIMING_PARAMS + PLANT_NODE_ONLY_PARAMS

ADAPTERS = ('simulated', 'udp')
ADAPTER_CHOICE = ParamSpec('adapter', STRING, 'simulated', "driver_node: 'simulated' (the "
                           'simulated truss with the hardware imperfections below) or '
                           "'udp' (a rig such as truss_device on UDP, device_address).",
                           choices=ADAPTERS, read_only=True)

# driver_node (the driver template) declares the adapters' parameters too
DRIVER_ADAPTER_PARAMS = [ADAPTER_CHOICE] + ADAPTER_PARAMS + UDP_PARAMS
DRIVER_NODE_PARAMS = PLANT_NODE_PARAMS + DRIVER_ADAPTER_PARAMS
