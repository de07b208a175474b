"""``truss_plant`` node: the plant side of the loop, around a :class:`TrussAdapter`.

All ROS work is here, all I/O behind the adapter (:mod:`truss_plant.adapter`): this node
reads the adapter once per plant step (h = pi/(plant_rate_factor Omega)), publishes every
sample on ``/truss/state`` (and ``/clock``), and writes the latest valid force command to
the adapter (zero-order hold). ``plant_node`` runs it with the exact simulated truss;
``driver_node`` (:mod:`truss_plant.driver_node`) with the simulated hardware adapter, and is
the template for a hardware driver. ``time_mode`` chooses the stepping:

* ``lockstep``: after the state of a control instant (every plant_rate_factor /
  control_rate_factor steps) the plant sets ``command_requested`` and waits for the
  ForceCommand with that step index, then integrates the next control interval. A command
  with any other step index is ignored and counted. If no answer comes within
  ``lockstep_timeout`` wall seconds the instant counts as timed out and the plant goes on
  with ``safe_force`` (before the first answer it re-sends the state instead: the
  controller may still be starting).
* ``realtime``: the stepping runs on a thread of its own (:class:`RateLoop`, as
  ros2_control's control loop; SCHED_FIFO at ``thread_priority``), on the steady clock at
  h * seconds_per_tau with an absolute schedule: each tick writes the newest valid command
  to the adapter and reads as many steps as wall time asks for, so the average rate never
  drifts; ticks that had to catch up count as late cycles. The executor thread only
  receives commands (and serves parameters and diagnostics); the adapter is used by the
  stepping thread alone. A command answering an older step than the last accepted is out
  of order and ignored. If no valid command came for ``command_timeout`` wall seconds (or
  none yet), the plant applies ``safe_force`` and keeps publishing; it resumes with the
  next valid command.

Commands that are non-finite or above ``command_limit`` are rejected (counted as invalid)
in both modes. The counters go to ``/diagnostics`` every second and to the log at shutdown.
"""

import threading
import time
from typing import Callable, List

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from truss_msgs.msg import ForceCommand, TrussState

from truss_plant.adapter import SimulatedTruss, TrussAdapter
from truss_plant.model import PLANT_PARAMS, PlantConfig, decimation
from truss_plant.node_parameters import PLANT_NODE_PARAMS
from truss_plant.parameters import ParamSpec, pick
from truss_plant.ros_interface import (CLOCK_QOS, CLOCK_TOPIC, COMMAND_TOPIC, LOOP_QOS,
                                       STATE_TOPIC, CounterDiagnostics,
                                       FlowControlledPublisher, RateLoop, StartupError,
                                       declare_validated, finite, on_parameter_change,
                                       spin_node, stamp_from_tau)
from truss_plant.watchdog import Watchdog


FAULT_COUNTERS = ('commands_ignored', 'commands_invalid', 'commands_out_of_order', 'timeouts',
                  'late_cycles', 'command_lapses')


def _check_plant(values: dict) -> None:
    PlantConfig.from_dict(pick(PLANT_PARAMS, values))
    decimation(values['plant_rate_factor'], values['control_rate_factor'])


def simulated_truss(params: dict) -> TrussAdapter:
    """The adapter of ``plant_node``: the exact simulated truss of the parameters."""
    return SimulatedTruss(PlantConfig.from_dict(pick(PLANT_PARAMS, params)))


class TrussPlantNode(Node):
    """The plant side; see the module docstring for the two time modes.

    ``make_adapter(params)`` builds the adapter from the validated parameters
    (``PLANT_NODE_PARAMS`` plus ``extra_params``, the adapter's own).
    """

    def __init__(self, make_adapter: Callable[[dict], TrussAdapter] = simulated_truss,
                 extra_params: List[ParamSpec] = ()):
        super().__init__('truss_plant')
        specs = PLANT_NODE_PARAMS + list(extra_params)
        self.params = declare_validated(self, specs, _check_plant)
        on_parameter_change(self, specs, lambda: self.params, _check_plant, self._apply_changes)
        p = self.params
        config = PlantConfig.from_dict(pick(PLANT_PARAMS, p))
        self.lockstep = p['time_mode'] == 'lockstep'
        self.adapter = make_adapter(p)
        if self.lockstep and not self.adapter.simulated:
            raise StartupError(f'time_mode lockstep needs a simulated adapter; '
                               f'{type(self.adapter).__name__} is hardware: use realtime')
        self.h = self.adapter.step_size
        self.step_index = -1          # of the last sample read
        self.sample = None
        self.decimation = decimation(p['plant_rate_factor'], p['control_rate_factor'])
        self.total_steps = config.steps_for_periods(p['periods']) if p['periods'] > 0 else None
        self.counters = dict(published=0, commands_applied=0, commands_ignored=0,
                             commands_invalid=0, commands_out_of_order=0, timeouts=0,
                             resent=0, late_cycles=0, command_lapses=0)
        self.diagnostics = CounterDiagnostics(self, self.counters, FAULT_COUNTERS,
                                              hardware_id=type(self.adapter).__name__)
        self.command_watchdog = Watchdog(p['command_timeout'])
        self.last_applied_step = -1
        # realtime: the newest valid command, handed from the executor to the stepping thread
        self.command_lock = threading.Lock()
        self.command_force = p['safe_force']
        self.stepping = None
        self.adapter.write(p['safe_force'])

        self.state_pub = FlowControlledPublisher(
            self.create_publisher(TrussState, STATE_TOPIC, LOOP_QOS),
            wait=self.lockstep)
        self.clock_pub = (self.create_publisher(ClockMsg, CLOCK_TOPIC, CLOCK_QOS)
                          if p['publish_clock'] else None)
        self.create_subscription(ForceCommand, COMMAND_TOPIC, self._on_command, LOOP_QOS)

        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.waiting_step = None      # lockstep: step index of the command we wait for
        self.deadline = 0.0
        self.answered_once = False
        self.started = False
        self.finished = False
        self.done = False             # ends the spin (shutdown_when_done)
        self.next_progress = 0
        self.ready_since = None
        self.wall_period = self.h * p['seconds_per_tau']
        self.gate = self.create_timer(0.01, self._wait_for_peers, clock=self.steady)
        length = f'{self.total_steps} steps' if self.total_steps else 'until shut down'
        self.get_logger().info(
            f"{p['time_mode']}: {type(self.adapter).__name__}, h = {self.h:.6g} tau, "
            f'{self.decimation} steps per control sample, {length}; waiting for '
            f"{p['expected_subscribers']} state subscriber(s) and a command publisher")

    def _apply_changes(self, changes: dict) -> None:
        with self.command_lock:
            self.params.update(changes)
            self.command_watchdog.timeout = self.params['command_timeout']

    def destroy_node(self) -> None:
        """Stop the stepping, log the counters once, release the adapter, then destroy."""
        if self.stepping is not None:
            self.stepping.stop()
        self.get_logger().info('shutting down; ' + ', '.join(
            f'{k} {v}' for k, v in self.counters.items()))
        self.adapter.close()
        super().destroy_node()

    # --- start-up -----------------------------------------------------------------------
    def _wait_for_peers(self) -> None:
        ready = (self.state_pub.get_subscription_count() >= self.params['expected_subscribers']
                 and (self.params['expected_subscribers'] == 0
                      or self.count_publishers(COMMAND_TOPIC) > 0))
        now = time.monotonic()
        if not ready:
            self.ready_since = None
            return
        if self.ready_since is None:
            self.ready_since = now        # let discovery settle in both directions
        if now - self.ready_since < 0.2:
            return
        self.gate.cancel()
        self.started = True
        self.get_logger().info('peers matched, stepping')
        if self.lockstep:
            self._read()
            self._publish_current(request=True)
            self.deadline = now + self.params['lockstep_timeout']
            self.create_timer(min(0.01, self.params['lockstep_timeout'] / 4), self._on_watchdog,
                              clock=self.steady)
        else:
            self.stepping = RateLoop(
                self.steady, int(round(self.wall_period * 1e9)), self._on_tick, 'stepping',
                self.params['thread_priority'],
                lambda reason: self.get_logger().warn(
                    f"thread_priority {self.params['thread_priority']}: SCHED_FIFO refused "
                    f'({reason}); stepping at normal priority'))
            self.stepping.start()

    # --- publishing ---------------------------------------------------------------------
    def _read(self) -> None:
        """Take the next sample from the adapter (one plant step on)."""
        self.sample = self.adapter.read()
        self.step_index += 1

    @property
    def tau(self) -> float:
        """tau = step h of the last sample (no accumulated rounding)."""
        return self.step_index * self.h

    def _state_msg(self, request: bool) -> TrussState:
        msg = TrussState()
        msg.header.stamp = stamp_from_tau(self.tau, self.params['seconds_per_tau'])
        msg.step = self.step_index
        msg.tau = self.tau
        msg.x = self.sample.x
        msg.x_dot = self.sample.x_dot
        msg.force = self.sample.force
        msg.command_requested = request
        return msg

    def _publish_current(self, request: bool) -> None:
        msg = self._state_msg(request)
        self.state_pub.publish(msg)
        if self.clock_pub is not None and msg.step % self.decimation == 0:
            self.clock_pub.publish(ClockMsg(clock=msg.header.stamp))
        self.counters['published'] += 1
        if request:
            self.waiting_step = msg.step
        if self.total_steps and msg.step >= self.next_progress:
            self.get_logger().info(f'progress: tau {msg.tau:.1f} of '
                                   f'{self.total_steps * self.h:.1f}')
            self.next_progress += max(self.total_steps // 20, 1)

    def _finish(self) -> None:
        self.finished = True
        self.waiting_step = None
        c = self.counters
        c['states_dropped'] = self.state_pub.dropped
        c['publish_retries'] = self.state_pub.retries
        self.get_logger().info(
            f"run complete: {self.step_index} steps, tau = {self.tau:.6g}; "
            + ', '.join(f'{k} {v}' for k, v in c.items()))
        self.done = self.params['shutdown_when_done']

    # --- lockstep -----------------------------------------------------------------------
    def _advance(self, force: float) -> None:
        """Hold ``force`` over one control interval, publishing every state."""
        self.adapter.write(force)
        self.waiting_step = None
        for i in range(self.decimation):
            if self.total_steps is not None and self.step_index + 1 >= self.total_steps:
                self._finish()
                return
            self._read()
            self._publish_current(request=(i == self.decimation - 1))
        self.deadline = time.monotonic() + self.params['lockstep_timeout']

    def _on_watchdog(self) -> None:
        if self.waiting_step is None or time.monotonic() < self.deadline:
            return
        if not self.answered_once:
            self.counters['resent'] += 1
            self.state_pub.publish(self._state_msg(request=True))
            self.deadline = time.monotonic() + self.params['lockstep_timeout']
            return
        self.counters['timeouts'] += 1
        self.get_logger().warn(
            f'no command for step {self.waiting_step} within '
            f"{self.params['lockstep_timeout']:g} s: going on with safe_force = "
            f"{self.params['safe_force']:g} ({self.counters['timeouts']} timeouts)",
            throttle_duration_sec=1.0)
        self._advance(self.params['safe_force'])

    # --- realtime -----------------------------------------------------------------------
    def _on_tick(self, due: int) -> bool:
        """Realtime, stepping thread: the ``due`` plant steps of this tick; False when done."""
        if due > 1:
            self.counters['late_cycles'] += 1
        self.adapter.write(self._realtime_force())
        for _ in range(due):
            if self.total_steps is not None and self.step_index + 1 >= self.total_steps:
                self._finish()
                return False
            self._read()
            self._publish_current(request=False)
        return True

    def _realtime_force(self) -> float:
        """The newest valid command, or safe_force while commands are stale (counted once)."""
        with self.command_lock:
            lapses = self.command_watchdog.lapses
            if not self.command_watchdog.expired(time.monotonic()):
                return self.command_force
            lapsed = self.command_watchdog.lapses > lapses
        if lapsed:
            self.counters['command_lapses'] += 1
            self.get_logger().warn(
                f"no valid command for {self.params['command_timeout']:g} s: applying "
                f"safe_force = {self.params['safe_force']:g} until commands return")
        return self.params['safe_force']

    # --- commands -----------------------------------------------------------------------
    def _on_command(self, msg: ForceCommand) -> None:
        if not (finite(msg.force) and abs(msg.force) <= self.params['command_limit']):
            self.counters['commands_invalid'] += 1
            self.get_logger().warn(
                f"ignored a force command outside the finite range |u| <= "
                f"{self.params['command_limit']:g} ({msg.force}; "
                f"{self.counters['commands_invalid']} so far)", throttle_duration_sec=1.0)
            return
        if not self.lockstep:
            if not self.started or self.finished:
                return
            if msg.step < self.last_applied_step:
                self.counters['commands_out_of_order'] += 1
                return
            self.last_applied_step = msg.step
            with self.command_lock:
                self.command_force = msg.force
                recovered = self.command_watchdog.feed(time.monotonic())
            if recovered:
                self.get_logger().info('commands are back: applying them again')
            self.counters['commands_applied'] += 1
            return
        if self.waiting_step is None or msg.step != self.waiting_step:
            self.counters['commands_ignored'] += 1
            return
        self.answered_once = True
        self.counters['commands_applied'] += 1
        self._advance(msg.force)


def main(args=None) -> int:
    """Entry point of ``ros2 run truss_plant plant_node``."""
    return spin_node(TrussPlantNode, 'truss_plant', args)


if __name__ == '__main__':
    raise SystemExit(main())
