"""The two timings of the controller node, one per ``time_mode`` (:data:`TIMING`).

* :class:`LockstepControl`: answers each state that requests a command, on the executor
  thread, stamped with the request's stamp (simulation time).
* :class:`RealtimeControl`: a :class:`~truss_runtime.rate_loop.RateLoop` on the node clock
  controls the newest valid state each control period; a late tick takes the samples it
  missed, at most :data:`MAX_CATCH_UP`.

Each is a strategy object of :class:`fuzzy_fl_controller.controller_node.FuzzyFLControllerNode`
(its ``node``): it uses the node's publishers, counters, lock and parameters; the module
docstring of :mod:`fuzzy_fl_controller.controller_node` describes the two modes in full.
"""

import time
from typing import TYPE_CHECKING, Optional

from truss_msgs.msg import TrussState
from truss_runtime.clocks import steady_clock
from truss_runtime.rate_loop import RateLoop

if TYPE_CHECKING:
    from fuzzy_fl_controller.controller_node import FuzzyFLControllerNode

MAX_CATCH_UP = 5                # realtime: control samples taken at most in one late tick


class LockstepControl:
    """Time mode ``lockstep`` of the controller: answer each request, on the executor thread.

    The command and status carry the request's stamp (simulation time).
    """

    def __init__(self, node: 'FuzzyFLControllerNode'):
        self.node = node
        self.pending_request: Optional[TrussState] = None
        self.matched = False
        self.timer = None

    def start(self) -> None:
        self.timer = self.node.create_timer(0.01, self.node.guarded(self._answer_pending),
                                            clock=steady_clock())

    def stop(self) -> None:
        if self.timer is not None:
            self.node.destroy_timer(self.timer)
            self.timer = None
        self.pending_request = None

    def loops(self) -> list:
        return []

    def on_state(self, msg: TrussState) -> None:
        self.node.take_state(msg)

    def on_rejected(self, msg: TrussState) -> None:
        """Answer a rejected state that requests a command with the safe command."""
        if msg.command_requested:
            self.request(msg)

    def on_accepted(self, msg: TrussState) -> None:
        if msg.command_requested:
            self.request(msg)

    def request(self, msg: TrussState) -> None:
        """Answer (or re-answer) the plant's request for step ``msg.step``."""
        node = self.node
        if node.last_command is not None and node.last_command.step == msg.step:
            node.counters['repeated_requests'] += 1
            node.command_pub.publish(node.last_command)
            return
        self.pending_request = msg
        self._answer_pending()

    def _subscribers_matched(self) -> bool:
        node = self.node
        n = node.params['expected_subscribers']
        return (node.command_pub.get_subscription_count() >= n
                and node.status_pub.get_subscription_count() >= n - 1)

    def _answer_pending(self) -> None:
        """Answer the open request once every expected subscriber is matched."""
        if self.pending_request is None:
            return
        if not self.matched:
            self.matched = self._subscribers_matched()
            if not self.matched:
                return
        msg = self.pending_request
        # open until answered: a control step that raises leaves it for the fault path's
        # safe command (safe_command_step)
        self.node.control(msg, msg.header.stamp)
        self.pending_request = None

    def safe_command_step(self) -> Optional[int]:
        """Step for the safe command of a deactivate (a fault, a stop): the open request's."""
        return self.pending_request.step if self.pending_request is not None else None


class RealtimeControl:
    """Time mode ``realtime`` of the controller: control the newest state each period.

    A RateLoop on the node clock (ROS time, so it follows ``/clock`` under
    ``use_sim_time``) takes the newest state each control period; command and status are
    stamped from the node clock.
    """

    def __init__(self, node: 'FuzzyFLControllerNode'):
        self.node = node
        self.loop: Optional[RateLoop] = None
        self.latest_state: Optional[TrussState] = None
        # (state, parameter generation, output) of the last control step: a catch-up sample
        # on the same state with the same parameters repeats that output, so an adaptive law
        # adapts once per state, as a repeated lockstep request does not adapt twice
        self.last_step = None

    def start(self) -> None:
        node = self.node
        period = node.controller.config.control_period * node.params['seconds_per_tau']
        prio = node.params['thread_priority']
        self.loop = RateLoop(
            node.get_clock(), int(round(period * 1e9)), self._on_period, 'control', prio,
            lambda reason: node.get_logger().warn(
                f'thread_priority {prio}: SCHED_FIFO refused ({reason}); controlling at '
                'normal priority'))
        self.loop.start()

    def stop(self) -> None:
        if self.loop is not None:
            self.loop.stop()
        with self.node.lock:
            self.latest_state = None

    def loops(self) -> list:
        return [self.loop] if self.loop is not None else []

    def on_state(self, msg: TrussState) -> None:
        with self.node.lock:
            self.node.take_state(msg)

    def on_rejected(self, msg: TrussState) -> None:
        pass                            # not a fresh state

    def on_accepted(self, msg: TrussState) -> None:
        self.latest_state = msg

    def _on_period(self, due: int) -> None:
        """Control thread: the ``due`` control samples of this tick.

        More than one is due when the tick came late (a late cycle): it takes the missed
        samples too (at most MAX_CATCH_UP, the rest of a long stall is dropped), so the rate
        never drifts.
        """
        node = self.node
        if due > 1:
            node.counters['late_cycles'] += 1
        for _ in range(min(due, MAX_CATCH_UP)):
            with node.lock:
                self._sample()

    def _sample(self) -> None:
        """One control sample from the newest valid state (or the safe command)."""
        node = self.node
        if self.latest_state is None:
            return                      # no plant seen yet: nothing to command
        now = time.monotonic()
        stamp = node.get_clock().now().to_msg()
        watchdog = node.state_watchdog
        lapses = watchdog.lapses
        if watchdog.expired(now):
            if watchdog.lapses > lapses:
                node.counters['state_lapses'] += 1
                node.get_logger().warn(
                    f"no valid state for {node.params['state_timeout']:g} s: publishing the "
                    'safe command (zero force) until fresh states return')
            node.publish_output(node.safe.safe('state_stale'), self.latest_state.step, stamp)
            return
        state, last = self.latest_state, self.last_step
        if last is not None and last[0] is state and last[1] == node.parameter_generation:
            node.publish_output(last[2], state.step, stamp)      # no second control step
            return
        self.last_step = (state, node.parameter_generation, node.control(state, stamp))

    def safe_command_step(self) -> Optional[int]:
        """Step for the safe command of a deactivate (a fault, a stop): the newest state's."""
        return self.latest_state.step if self.latest_state is not None else None


TIMING = {'lockstep': LockstepControl, 'realtime': RealtimeControl}     # by time_mode
