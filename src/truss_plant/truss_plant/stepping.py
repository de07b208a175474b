"""The two steppings of the plant node, one per ``time_mode`` (:data:`STEPPING`).

* :class:`LockstepStepping`: after the state of a control instant the plant requests a
  command and waits for the one with that step index, then integrates the next control
  interval; ``lockstep_timeout`` without an answer goes on with ``safe_force``.
* :class:`RealtimeStepping`: a :class:`~truss_runtime.rate_loop.RateLoop` on the steady
  clock steps the adapter at h * seconds_per_tau; stale commands give way to ``safe_force``.

Each is a strategy object of :class:`truss_plant.plant_node.TrussPlantNode` (its ``node``):
it uses the node's adapter, publishers, counters and parameters; the module docstring of
:mod:`truss_plant.plant_node` describes the two modes in full.
"""

import time
from typing import TYPE_CHECKING, Optional

from truss_msgs.msg import ForceCommand
from truss_runtime.contract import stamp_from_tau
from truss_runtime.rate_loop import RateLoop

if TYPE_CHECKING:
    from truss_plant.plant_node import TrussPlantNode


class LockstepStepping:
    """Time mode ``lockstep`` of the plant: one control interval per answered request.

    Runs on the executor thread alone (the command subscription and a steady watchdog timer).
    Every message is stamped in simulation time tau * seconds_per_tau.
    """

    def __init__(self, node: 'TrussPlantNode'):
        self.node = node
        self.waiting_step: Optional[int] = None   # step index of the command we wait for
        self.deadline = 0.0
        self.answered_once = False
        self.watchdog_timer = None

    def stamp(self):
        """Return the simulation time of the last sample (the stamp of every lockstep message)."""
        return stamp_from_tau(self.node.tau, self.node.params['seconds_per_tau'])

    def start(self) -> None:
        """Peers matched: publish the current state (the first one read now) with a request."""
        node = self.node
        if node.sample is None:
            node.read_sample()
        self._request()
        timeout = node.params['lockstep_timeout']
        self.watchdog_timer = node.create_timer(min(0.01, timeout / 4),
                                                node.guarded(self._on_watchdog),
                                                clock=node.steady)

    def stop(self) -> None:
        """Stop waiting for commands (the watchdog timer is destroyed)."""
        if self.watchdog_timer is not None:
            self.node.destroy_timer(self.watchdog_timer)
            self.watchdog_timer = None
        self.waiting_step = None

    def loops(self) -> list:
        return []

    def finished(self) -> None:
        self.waiting_step = None

    def _request(self) -> None:
        self.node.publish_current(request=True)
        self.waiting_step = self.node.step_index
        self.deadline = time.monotonic() + self.node.params['lockstep_timeout']

    def _advance(self, force: float) -> None:
        """Hold ``force`` over one control interval, publishing every state."""
        node = self.node
        node.write_force(force)
        self.waiting_step = None
        for i in range(node.decimation):
            if node.total_steps is not None and node.step_index + 1 >= node.total_steps:
                node.finish()
                return
            node.read_sample()
            last = i == node.decimation - 1
            if last:
                self._request()
            else:
                node.publish_current(request=False)

    def _on_watchdog(self) -> None:
        node = self.node
        if self.waiting_step is None or time.monotonic() < self.deadline:
            return
        if not self.answered_once:
            node.counters['resent'] += 1
            node.state_pub.publish(node.state_msg(request=True))
            self.deadline = time.monotonic() + node.params['lockstep_timeout']
            return
        node.counters['timeouts'] += 1
        node.get_logger().warn(
            f'no command for step {self.waiting_step} within '
            f"{node.params['lockstep_timeout']:g} s: going on with safe_force = "
            f"{node.params['safe_force']:g} ({node.counters['timeouts']} timeouts)",
            throttle_duration_sec=1.0)
        self._advance(node.params['safe_force'])

    def on_command(self, msg: ForceCommand) -> None:
        """Take a valid command: it answers the open request, or is ignored (counted)."""
        if self.waiting_step is None or msg.step != self.waiting_step:
            self.node.counters['commands_ignored'] += 1
            return
        self.answered_once = True
        self.node.counters['commands_applied'] += 1
        self._advance(msg.force)


class RealtimeStepping:
    """Time mode ``realtime`` of the plant: a RateLoop on the steady clock steps the adapter.

    The stepping thread alone calls the adapter; the executor thread hands it the newest
    valid command under ``command_lock``. Messages are stamped from the node clock (wall
    time, or ``/clock`` under ``use_sim_time``; a plant that publishes ``/clock`` itself is
    that clock: its stamps are tau * seconds_per_tau).
    """

    def __init__(self, node: 'TrussPlantNode'):
        self.node = node
        self.loop: Optional[RateLoop] = None
        p = node.params
        self.own_clock = p['publish_clock'] and node.get_parameter('use_sim_time').value

    def stamp(self):
        """Return the node clock now (see the class docstring)."""
        if self.own_clock:
            return stamp_from_tau(self.node.tau, self.node.params['seconds_per_tau'])
        return self.node.get_clock().now().to_msg()

    def start(self) -> None:
        node = self.node
        prio = node.params['thread_priority']
        self.loop = RateLoop(
            node.steady, int(round(node.wall_period * 1e9)), self._on_tick, 'stepping', prio,
            lambda reason: node.get_logger().warn(
                f'thread_priority {prio}: SCHED_FIFO refused ({reason}); stepping at normal '
                'priority'))
        self.loop.start()

    def stop(self) -> None:
        """Stop the stepping thread (a tick in progress completes)."""
        if self.loop is not None:
            self.loop.stop()

    def loops(self) -> list:
        return [self.loop] if self.loop is not None else []

    def finished(self) -> None:
        pass

    def _on_tick(self, due: int) -> bool:
        """Step the ``due`` plant steps of this tick (stepping thread); False when done.

        An exception (the adapter's, say) writes ``safe_force`` at once if the actuator can
        still be written, then ends the thread; the heartbeat takes the fault path.
        """
        node = self.node
        try:
            if due > 1:
                node.counters['late_cycles'] += 1
            node.write_force(self._force())
            for _ in range(due):
                if node.total_steps is not None and node.step_index + 1 >= node.total_steps:
                    node.finish()
                    return False
                node.read_sample()
                node.publish_current(request=False)
            return True
        except Exception:
            try:
                node.write_force(node.params['safe_force'])
            except Exception:
                pass                       # reported by the fault path
            raise

    def _force(self) -> float:
        """Return the newest valid command, or safe_force while commands are stale."""
        node = self.node
        with node.command_lock:
            lapses = node.command_watchdog.lapses
            if not node.command_watchdog.expired(time.monotonic()):
                return node.command_force
            lapsed = node.command_watchdog.lapses > lapses
        if lapsed:
            node.counters['command_lapses'] += 1
            node.get_logger().warn(
                f"no valid command for {node.params['command_timeout']:g} s: applying "
                f"safe_force = {node.params['safe_force']:g} until commands return")
        return node.params['safe_force']

    def on_command(self, msg: ForceCommand) -> None:
        """Take a valid command: the newest one in step order goes to the stepping thread."""
        node = self.node
        if not node.started or node.finished:
            return
        if msg.step < node.last_applied_step or msg.step > node.step_index:
            # older than the last applied, or answering a state this plant never sent (a
            # controller still on the step of a plant that ran before this one)
            node.counters['commands_out_of_order'] += 1
            return
        node.last_applied_step = msg.step
        with node.command_lock:
            node.command_force = msg.force
            recovered = node.command_watchdog.feed(time.monotonic())
        if recovered:
            node.get_logger().info('commands are back: applying them again')
        node.counters['commands_applied'] += 1


STEPPING = {'lockstep': LockstepStepping, 'realtime': RealtimeStepping}   # by time_mode
