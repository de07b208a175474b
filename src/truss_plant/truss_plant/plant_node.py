"""``truss_plant`` node: the plant side of the loop, around a :class:`TrussAdapter`.

All ROS work is here, all I/O behind the adapter (:mod:`truss_plant.hardware.adapter`): this
node reads the adapter once per plant step (h = pi/(plant_rate_factor Omega)), publishes every
sample on ``truss/state`` (relative to the node's namespace; and ``/clock``), and writes the
latest valid force command to the adapter (zero-order hold). ``plant_node`` runs it with the
exact simulated truss; ``driver_node`` (:mod:`truss_plant.driver_node`) with the simulated
hardware adapter, and is the template for a hardware driver. ``time_mode`` chooses the
stepping:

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

Stamps (one time base): lockstep, simulation time tau * seconds_per_tau; realtime, the node
clock at publication (wall time, or ``/clock`` under ``use_sim_time``: the plant publishing
``/clock`` is that clock, and stamps tau * seconds_per_tau). ``/clock`` always carries
simulation time. Each mode is a strategy object (:mod:`truss_plant.stepping`:
:class:`~truss_plant.stepping.LockstepStepping`, :class:`~truss_plant.stepping.RealtimeStepping`).

A lifecycle node (:mod:`truss_runtime.managed_node`): configure makes and opens the adapter,
activate steps, deactivate writes ``safe_force`` and stops (the adapter is kept), cleanup
closes it; a stop (SIGINT, SIGTERM, shutdown) from any state does what deactivate and cleanup
do; any exception of the adapter or a tick is a fault (``safe_force`` where possible,
``/diagnostics`` ERROR, on_error). The status's ``output_force`` is the last force written
to the adapter, after each deactivate and stop.

Commands that are non-finite or above ``command_limit`` are rejected (counted as invalid)
in both modes. The counters go to ``/diagnostics`` every second and to the log at shutdown.
"""

import threading
import time
from typing import Callable, List, Optional

from rosgraph_msgs.msg import Clock as ClockMsg

from truss_msgs.msg import ForceCommand, TrussState
from truss_plant.core.model import PLANT_PARAMS, PlantConfig, decimation
from truss_plant.hardware.adapter import SimulatedTruss, TrussAdapter
from truss_plant.parameters import PLANT_NODE_PARAMS
from truss_plant.stepping import STEPPING
from truss_runtime.clocks import steady_clock
from truss_runtime.contract import (
    CLOCK,
    COMMAND,
    STATE,
    FlowControlledPublisher,
    finite,
    stamp_from_tau,
)
from truss_runtime.managed_node import ManagedNode
from truss_runtime.params import ParamSpec, pick
from truss_runtime.spin import StartupError, spin_node
from truss_runtime.watchdog import Watchdog

FAULT_COUNTERS = ('commands_ignored', 'commands_invalid', 'commands_out_of_order', 'timeouts',
                  'late_cycles', 'command_lapses')


def _check_plant(values: dict) -> None:
    PlantConfig.from_dict(pick(PLANT_PARAMS, values))
    decimation(values['plant_rate_factor'], values['control_rate_factor'])


def simulated_truss(params: dict) -> TrussAdapter:
    """Return the adapter of ``plant_node``: the exact simulated truss of the parameters."""
    return SimulatedTruss(PlantConfig.from_dict(pick(PLANT_PARAMS, params)))


class TrussPlantNode(ManagedNode):
    """The plant side, a lifecycle node; see the module docstring for the two time modes.

    ``make_adapter(params)`` builds the adapter from the validated parameters
    (``PLANT_NODE_PARAMS`` plus ``extra_params``, the adapter's own) at configure.
    """

    def __init__(self, make_adapter: Callable[[dict], TrussAdapter] = simulated_truss,
                 extra_params: List[ParamSpec] = ()):
        super().__init__('truss_plant', PLANT_NODE_PARAMS + list(extra_params), _check_plant)
        self.make_adapter = make_adapter
        self.counters = dict(published=0, commands_applied=0, commands_ignored=0,
                             commands_invalid=0, commands_out_of_order=0, timeouts=0,
                             resent=0, late_cycles=0, command_lapses=0)
        self.steady = steady_clock()
        self.adapter: Optional[TrussAdapter] = None
        self.stepping = None
        self.state_pub = self.clock_pub = self.command_sub = None
        self.gate = None
        self.finished = False         # the configured periods are simulated (drain's cue)
        self.output_force: Optional[float] = None    # the last force written to the adapter
        self.dropped_before = self.retries_before = 0
        # realtime: the newest valid command, handed from the executor to the stepping thread
        self.command_lock = threading.Lock()
        self.start_managed(self.counters, FAULT_COUNTERS, live=self._publisher_counters)

    def _publisher_counters(self) -> dict:
        pub = self.state_pub
        adapter_counters = dict(self.adapter.counters) if self.adapter is not None else {}
        return dict(adapter_counters,
                    states_dropped=self.dropped_before + (pub.dropped if pub else 0),
                    publish_retries=self.retries_before + (pub.retries if pub else 0))

    # --- lifecycle ----------------------------------------------------------------------
    def configure(self, p: dict) -> None:
        """Make and open the adapter, create the topics; the output starts at safe_force."""
        config = PlantConfig.from_dict(pick(PLANT_PARAMS, p))
        adapter = self.make_adapter(p)
        if p['time_mode'] == 'lockstep' and not adapter.simulated:
            raise StartupError(f'time_mode lockstep needs a simulated adapter; '
                               f'{type(adapter).__name__} is hardware: use realtime')
        self.adapter = adapter
        self.diagnostics.hardware_id = type(adapter).__name__
        self.diagnostics.fault_keys = FAULT_COUNTERS + tuple(adapter.fault_counters)
        self.shutdown_on_fault = p['shutdown_when_done']
        adapter.open()
        self.h = adapter.step_size
        self.step_index = -1          # of the last sample read
        self.sample = None
        self.decimation = decimation(p['plant_rate_factor'], p['control_rate_factor'])
        self.total_steps = config.steps_for_periods(p['periods']) if p['periods'] > 0 else None
        self.command_watchdog = Watchdog(p['command_timeout'])
        self.last_applied_step = -1
        self.command_force = p['safe_force']
        self.started = False
        self.finished = False
        self.next_progress = 0
        self.wall_period = self.h * p['seconds_per_tau']
        self.write_force(p['safe_force'])
        self.stepping = STEPPING[p['time_mode']](self)
        self.state_pub = FlowControlledPublisher(
            self.create_publisher(TrussState, STATE.name, STATE.qos),
            wait=p['time_mode'] == 'lockstep')
        self.clock_pub = (self.create_publisher(ClockMsg, CLOCK.name, CLOCK.qos)
                          if p['publish_clock'] else None)
        self.command_sub = self.create_subscription(ForceCommand, COMMAND.name,
                                                    self.guarded(self._on_command),
                                                    COMMAND.qos)
        length = f'{self.total_steps} steps' if self.total_steps else 'until shut down'
        self.get_logger().info(
            f"{p['time_mode']}: {type(adapter).__name__}, h = {self.h:.6g} tau, "
            f'{self.decimation} steps per control sample, {length}')

    def activate(self) -> None:
        """Wait for the peers (a steady timer), then start the time mode."""
        self.ready_since = None
        self.gate = self.create_timer(0.01, self.guarded(self._wait_for_peers),
                                      clock=self.steady)
        self.get_logger().info(
            f"waiting for {self.params['expected_subscribers']} state subscriber(s) and a "
            'command publisher')

    def deactivate(self) -> None:
        """Stop stepping and write safe_force (if the actuator can still be written).

        The status's ``output_force`` then says the last force written (safe_force, or what
        the actuator last took if the write failed).
        """
        if self.gate is not None:
            self.destroy_timer(self.gate)
            self.gate = None
        if self.stepping is not None:
            self.stepping.stop()
        self.started = False
        if self.adapter is not None:
            try:
                self.write_force(self.params['safe_force'])
            except Exception as exc:
                self.get_logger().error(f'safe_force could not be written: '
                                        f'{type(exc).__name__}: {exc}')
            self.status.update(output_force=self.output_force)

    def release(self) -> None:
        """Destroy the topics and close the adapter (zero force)."""
        if self.state_pub is not None:
            self.dropped_before += self.state_pub.dropped
            self.retries_before += self.state_pub.retries
            self.destroy_publisher(self.state_pub.publisher)
        if self.clock_pub is not None:
            self.destroy_publisher(self.clock_pub)
        if self.command_sub is not None:
            self.destroy_subscription(self.command_sub)
        self.state_pub = self.clock_pub = self.command_sub = None
        self.stepping = None
        if self.adapter is not None:
            try:
                self.adapter.close()
            except Exception as exc:
                self.get_logger().error(f'adapter close failed: {type(exc).__name__}: {exc}')
            self.adapter = None

    def loops(self) -> list:
        return self.stepping.loops() if self.stepping is not None else []

    def apply_changes(self, changes: dict) -> None:
        with self.command_lock:
            self.params.update(changes)
            if self.adapter is not None:
                self.command_watchdog.timeout = self.params['command_timeout']

    # --- start-up -----------------------------------------------------------------------
    def _wait_for_peers(self) -> None:
        ready = (self.state_pub.get_subscription_count() >= self.params['expected_subscribers']
                 and (self.params['expected_subscribers'] == 0
                      or self.count_publishers(COMMAND.name) > 0))
        now = time.monotonic()
        if not ready:
            self.ready_since = None
            return
        if self.ready_since is None:
            self.ready_since = now        # let discovery settle in both directions
        if now - self.ready_since < 0.2:
            return
        self.destroy_timer(self.gate)
        self.gate = None
        self.started = True
        self.get_logger().info('peers matched, stepping')
        self.stepping.start()

    # --- the adapter --------------------------------------------------------------------
    def write_force(self, force: float) -> None:
        """Command the actuator force ``force`` (nondimensional u) and remember it.

        Called by the thread that owns the adapter (the stepping thread in realtime, else
        the executor's); raises what the adapter's ``write`` raises.
        """
        self.adapter.write(force)
        self.output_force = force

    # --- publishing ---------------------------------------------------------------------
    def read_sample(self) -> None:
        """Take the next sample from the adapter (one plant step on)."""
        self.sample = self.adapter.read()
        self.step_index += 1

    @property
    def tau(self) -> float:
        """Return the time of the last sample, tau = step * h (no accumulated rounding)."""
        return self.step_index * self.h

    def state_msg(self, request: bool) -> TrussState:
        """TrussState of the last sample, stamped by the time mode."""
        msg = TrussState()
        msg.header.stamp = self.stepping.stamp()
        msg.step = self.step_index
        msg.tau = self.tau
        msg.x = self.sample.x
        msg.x_dot = self.sample.x_dot
        msg.force = self.sample.force
        msg.command_requested = request
        return msg

    def publish_current(self, request: bool) -> None:
        """Publish the state of the last sample, and ``/clock`` at a control instant.

        ``/clock`` carries the simulation time tau * seconds_per_tau, and only with
        ``publish_clock``.
        """
        msg = self.state_msg(request)
        self.state_pub.publish(msg)
        if self.clock_pub is not None and msg.step % self.decimation == 0:
            self.clock_pub.publish(ClockMsg(
                clock=stamp_from_tau(self.tau, self.params['seconds_per_tau'])))
        self.counters['published'] += 1
        if self.total_steps and msg.step >= self.next_progress:
            self.status.update(progress={'tau': msg.tau, 'tau_end': self.total_steps * self.h})
            self.get_logger().info(f'progress: tau {msg.tau:.1f} of '
                                   f'{self.total_steps * self.h:.1f}')
            self.next_progress += max(self.total_steps // 20, 1)

    def finish(self) -> None:
        """End the run once the configured periods are simulated: stop stepping.

        The node exits afterwards when ``shutdown_when_done`` is set.
        """
        self.finished = True
        self.stepping.finished()
        c = dict(self.counters, **self._publisher_counters())
        self.status.update(progress={'tau': self.tau, 'tau_end': self.tau},
                           run_complete={'steps': self.step_index, 'tau': self.tau}, counters=c)
        self.get_logger().info(
            f"run complete: {self.step_index} steps, tau = {self.tau:.6g}; "
            + ', '.join(f'{k} {v}' for k, v in c.items()))
        self.done = self.params['shutdown_when_done']

    def drain(self, executor) -> None:
        """Wait until every subscriber acknowledged the last states (spin_node's last call).

        Only after a run this node finished itself, and at most ``ack_timeout`` seconds:
        destroying the writer takes with it what a slow reader has not yet taken, and the
        last states of a run are published after the last command. Readers acknowledge on
        the writer's heartbeat: with config/fastdds_profiles.xml (every 50 ms) the wait ends
        within tens of ms, with Fast DDS's default (3 s) it runs out.
        """
        timeout = self.params['ack_timeout']
        if self.finished and self.state_pub is not None and timeout > 0:
            start = time.monotonic()
            acknowledged = self.state_pub.wait_for_all_acked(timeout)
            self.status.update(acknowledged=acknowledged)
            if acknowledged:
                self.get_logger().info(f'last states acknowledged by every subscriber in '
                                       f'{time.monotonic() - start:.3f} s')
            else:
                self.get_logger().warn(f'last states not acknowledged by every subscriber '
                                       f'within ack_timeout {timeout:g} s: a slow or killed '
                                       'reader may miss them (FASTRTPS_DEFAULT_PROFILES_FILE '
                                       'not config/fastdds_profiles.xml?)')

    # --- commands -----------------------------------------------------------------------
    def _on_command(self, msg: ForceCommand) -> None:
        if not (finite(msg.force) and abs(msg.force) <= self.params['command_limit']):
            self.counters['commands_invalid'] += 1
            self.get_logger().warn(
                f"ignored a force command outside the finite range |u| <= "
                f"{self.params['command_limit']:g} ({msg.force}; "
                f"{self.counters['commands_invalid']} so far)", throttle_duration_sec=1.0)
            return
        if self.active and self.stepping is not None:
            self.stepping.on_command(msg)


def main(args=None) -> int:
    """Entry point of ``ros2 run truss_plant plant_node``."""
    return spin_node(TrussPlantNode, 'truss_plant', args)


if __name__ == '__main__':
    raise SystemExit(main())
