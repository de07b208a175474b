"""Running the plant check: in a context of its own, then reported.

:func:`run_check` (a private context, the node, the clauses) and :func:`check_and_report`
(what ``scripts/check_plant`` does: exit code 0, 1, 2 or 130).
"""

import json
import signal
import sys
from typing import List, Optional, Sequence, Tuple

import rclpy
from rclpy.exceptions import InvalidNamespaceException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerOptions

from truss_plant.check_plant.clauses import (
    Clause,
    clause_handshake,
    clause_jitter,
    clause_monotonic,
    clause_qos,
    clause_rate,
    clause_response,
    clause_types,
    no_plant_report,
    node_names,
    qos_name,
)
from truss_plant.check_plant.observe import Observation, PlantChecker, Timing, load_timing
from truss_plant.check_plant.report import format_report, json_report
from truss_runtime.contract import STATE


class UsageError(ValueError):
    """The check cannot run as asked (options, parameter file, a controller running)."""


def run_check(timing: Timing, mode: str = 'auto', duration: float = 5.0, timeout: float = 10.0,
              max_jitter_us: Optional[float] = None,
              ros_args: Sequence[str] = ()) -> Tuple[Observation, List[Clause]]:
    """Init a private context, run the check, return the observation and the clauses.

    ``mode``: 'auto' (lockstep if a received state has command_requested), 'lockstep' or
    'realtime', decided once and used by every clause; ``duration``: the observation window
    (s); ``timeout``: seconds to wait for a plant and its first states; ``max_jitter_us``:
    realtime bound on p99 |inter-arrival - period| (None: half a period); ``ros_args``: ROS
    command line arguments of the check's node (``--ros-args -r __ns:=/rig_a`` checks the
    plant of that namespace). Raises UsageError when a controller publishes commands or the
    ROS arguments are not usable.
    """
    context = rclpy.Context()
    try:
        rclpy.init(context=context, args=['check_plant', *ros_args],
                   signal_handler_options=SignalHandlerOptions.NO)
    except _rclpy.RCLError as exc:
        raise UsageError(f'bad ROS arguments {" ".join(ros_args)}: {exc}') from None
    node = None
    try:
        try:
            node = PlantChecker(context, timing, mode, duration)
        except (InvalidNamespaceException, _rclpy.RCLError) as exc:
            raise UsageError(f'bad ROS arguments {" ".join(ros_args)}: {exc}') from None
        state_pubs, command_subs, controllers = node.discover(timeout)
        if controllers:
            raise UsageError(f'{node_names(controllers)} publishes {node.command_topic}: stop '
                             'the controller first, the check stands in for it')
        obs = node.obs
        namespace = obs.namespace
        if not state_pubs:
            return obs, no_plant_report(f'no publisher on {node.state_topic} within '
                                        f'{timeout:g} s', namespace)
        clauses = [clause_types(state_pubs, command_subs, namespace),
                   clause_qos(state_pubs, command_subs)]
        if not any(i.topic_type == STATE.type_name for i in state_pubs):
            return obs, clauses + no_plant_report(
                f'{node.state_topic} is not {STATE.type_name}', namespace)[2:]
        reliable = all(qos_name(i.qos_profile.reliability) == 'RELIABLE' for i in state_pubs)
        node.subscribe(reliable)
        if not node.spin_for(timeout, lambda: bool(obs.mode)):
            reason = (f'{len(obs.states)} states within {timeout:g} s' if obs.states else
                      f'no state received within {timeout:g} s')
            return obs, clauses + no_plant_report(reason, namespace)[2:]
        try:
            if obs.mode == 'lockstep':
                node.run_lockstep(timeout)
            else:
                node.run_realtime()
        except KeyboardInterrupt:
            node.stop_force()
            raise
        controllers = node.others(node.get_publishers_info_by_topic(node.command_topic))
        if controllers:
            raise UsageError(f'{node_names(controllers)} published {node.command_topic} during '
                             'the check, which is therefore void: stop the controller first')
        clauses += [clause_rate(obs, timing),
                    clause_jitter(obs, timing, max_jitter_us),
                    clause_monotonic(obs, timing),
                    clause_response(obs, timing),
                    clause_handshake(obs, timing)]
        return obs, clauses
    finally:
        if node is not None:
            node.executor_.shutdown()
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def check_and_report(params_file: str, overrides: Sequence[str] = (), mode: str = 'auto',
                     duration: float = 5.0, timeout: float = 10.0,
                     max_jitter_us: Optional[float] = None, json_path: Optional[str] = None,
                     ros_args: Sequence[str] = ()) -> int:
    """Run the whole check as ``scripts/check_plant`` does; return its exit status.

    The timing from ``params_file`` and ``overrides``, :func:`run_check`, the report on stdout
    (and as JSON in ``json_path``).

    The exit status: 0 if every clause passes, 1 if any fails, 2 on bad usage (a bad
    parameter file or ROS argument, a controller running, an unwritable ``json_path``; the
    reason on stderr), 130 when interrupted (SIGINT or SIGTERM).
    """
    try:
        timing = load_timing(params_file, list(overrides))
    except ValueError as exc:  # ParameterError and ParameterFileError are ValueErrors
        print(f'check_plant: error: {exc}', file=sys.stderr)
        return 2
    previous = signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        obs, clauses = run_check(timing, mode, duration, timeout, max_jitter_us, ros_args)
    except UsageError as exc:
        print(f'check_plant: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('check_plant: interrupted', file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(format_report(obs, timing, clauses))
    if json_path:
        try:
            with open(json_path, 'w', encoding='utf-8') as f:
                json.dump(json_report(obs, timing, clauses), f, indent=2)
                f.write('\n')
        except OSError as exc:
            print(f'check_plant: error: cannot write {json_path}: {exc.strerror}',
                  file=sys.stderr)
            return 2
    return 0 if all(c.passed for c in clauses) else 1
