"""What the plant check sees: the plant's timing and what the check's node observed.

The :class:`PlantChecker` node stands in for the controller and records every state (an
:class:`Observation`).

The node reads the graph, subscribes to the states (reliable, as the controller does, unless
the plant only offers best effort), decides the time mode once from the states it receives
(``auto``: lockstep when a state requests a command) and then answers the lockstep requests
or commands at the control rate (realtime), as the module :mod:`truss_plant.check_plant`
describes.
"""

from dataclasses import dataclass, field
import time
from typing import List, Optional, Tuple

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from truss_plant.core.model import PLANT_PARAMS, PlantConfig, decimation
from truss_plant.parameters import PLANT_NODE, PLANT_NODE_PARAMS
from truss_runtime import param_files
from truss_runtime.contract import COMMAND, MONITOR_QOS, STATE, wait_for_all_acked
from truss_runtime.params import pick, validate

FORCES = (0.01, 0.02)           # commanded in the first and the second half of the window
WRONG_STEP_FORCE = -0.01        # carried by the wrong-step commands of the handshake clause
SETTLE_S = 0.3                  # discovery settle after the plant appeared
PROBE_WAIT_S = 0.3              # lockstep: wait after a wrong-step command (capped below)
STOP_ACK_S = 0.5                # realtime: wait for the final zero command's acknowledgment


@dataclass(frozen=True)
class Timing:
    """The timing the plant is configured with (from its parameter file)."""

    h: float
    decimation: int
    seconds_per_tau: float
    time_mode: str
    lockstep_timeout: float

    @property
    def period_s(self) -> float:
        """Wall (ROS) seconds per plant step."""
        return self.h * self.seconds_per_tau

    @property
    def control_period_s(self) -> float:
        """Wall (ROS) seconds per control sample."""
        return self.decimation * self.period_s


def load_timing(params_file: str, overrides: List[str]) -> Timing:
    """Plant timing from a ROS 2 parameter file plus ``--set`` overrides (validated).

    Parameters the plant node does not have (a driver's own) are passed over.
    """
    tree = param_files.apply_overrides(param_files.load_parameter_file(params_file), overrides)
    values = validate(PLANT_NODE_PARAMS,
                      pick(PLANT_NODE_PARAMS, param_files.node_parameters(tree, PLANT_NODE)),
                      owner=PLANT_NODE)
    return Timing(h=PlantConfig.from_dict(pick(PLANT_PARAMS, values)).step_size,
                  decimation=decimation(values['plant_rate_factor'],
                                        values['control_rate_factor']),
                  seconds_per_tau=values['seconds_per_tau'], time_mode=values['time_mode'],
                  lockstep_timeout=values['lockstep_timeout'])


@dataclass
class Answer:
    """A lockstep request the check answered."""

    step: int
    force: float
    index: int                  # index in ``states`` of the request state


@dataclass
class Observation:
    """Everything the check saw; the clauses are computed from it."""

    mode: str = ''                  # the time mode, decided once from the states
    mode_reason: str = ''
    namespace: str = '/'            # where the contract's topics were checked
    states: List[Tuple[int, object]] = field(default_factory=list)  # (arrival ns, msg)
    sent: List[int] = field(default_factory=list)   # source timestamps (ns; 0: unknown)
    answers: List[Answer] = field(default_factory=list)
    resent_requests: int = 0
    repeated_answers: int = 0
    probe: Optional[dict] = None
    switches: List[Tuple[int, float]] = field(default_factory=list)  # realtime (ns, force)
    window: Tuple[int, int] = (0, 0)                                  # realtime (ns, ns)


class PlantChecker(Node):
    """Stands in for the controller: reads the graph, subscribes, answers, records."""

    def __init__(self, context, timing: Timing, mode: str, duration: float):
        super().__init__('check_plant', context=context)
        self.timing = timing
        self.requested_mode = mode
        self.duration = duration
        self.obs = Observation(namespace=self.get_namespace())
        self.state_topic = STATE.resolve(self.get_namespace())
        self.command_topic = COMMAND.resolve(self.get_namespace())
        self.command_pub = self.create_publisher(COMMAND.msg_class(), self.command_topic,
                                                 COMMAND.qos)
        self.subscription = None
        self.executor_ = SingleThreadedExecutor(context=context)
        self.executor_.add_node(self)
        self._quiet_run = 0          # consecutive non-request states (mode detection)
        self._window_end = None      # lockstep: monotonic end of the answering window
        self._half = None            # lockstep: from here FORCES[1], and the probe
        self._probing = None         # (request msg, monotonic time) while probing
        self._finished = False
        self._target = None          # realtime: force commanded now

    # --- graph ----------------------------------------------------------------------
    def _is_self(self, info) -> bool:
        return info.node_name == self.get_name() and info.node_namespace == \
            self.get_namespace()

    def others(self, infos) -> list:
        """Endpoint infos of nodes other than this one."""
        return [i for i in infos if not self._is_self(i)]

    def spin_for(self, seconds: float, until=None) -> bool:
        """Spin ``seconds`` or until ``until()``; the final value of ``until()``."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if until is not None and until():
                return True
            self.executor_.spin_once(timeout_sec=min(0.01, max(deadline - time.monotonic(),
                                                               0.0)))
        return bool(until and until())

    def discover(self, timeout: float) -> Tuple[list, list, list]:
        """Wait for a state publisher; (state publishers, command subscribers, controllers)."""
        def state_pubs():
            return self.others(self.get_publishers_info_by_topic(self.state_topic))

        found = self.spin_for(timeout, lambda: bool(state_pubs()))
        # the plant's other endpoints and any controller show up within the settle time
        self.spin_for(SETTLE_S)
        controllers = self.others(self.get_publishers_info_by_topic(self.command_topic))
        if not found:
            return [], [], controllers
        self.spin_for(1.0, lambda: bool(self.others(
            self.get_subscriptions_info_by_topic(self.command_topic))))

        def names_known():
            # an endpoint can be discovered before the name of its node
            infos = (self.get_publishers_info_by_topic(self.state_topic)
                     + self.get_subscriptions_info_by_topic(self.command_topic)
                     + self.get_publishers_info_by_topic(self.command_topic))
            return not any(i.node_name.startswith('_NODE_NAME_UNKNOWN') for i in infos)

        self.spin_for(1.0, names_known)
        controllers = self.others(self.get_publishers_info_by_topic(self.command_topic))
        command_subs = self.others(self.get_subscriptions_info_by_topic(self.command_topic))
        return state_pubs(), command_subs, controllers

    def subscribe(self, reliable: bool) -> None:
        """Subscribe to the states, reliable unless the plant only offers best effort."""
        self.subscription = self.create_subscription(
            STATE.msg_class(), self.state_topic, self._on_state,
            STATE.qos if reliable else MONITOR_QOS)

    # --- receiving --------------------------------------------------------------------
    def _on_state(self, msg, info) -> None:
        arrival = info.get('received_timestamp') or time.time_ns()
        obs = self.obs
        obs.states.append((arrival, msg))
        obs.sent.append(info.get('source_timestamp') or 0)
        if not obs.mode:
            self._detect(msg)
        if obs.mode == 'lockstep' and msg.command_requested and not self._finished:
            self._on_request(msg)

    def _detect(self, msg) -> None:
        obs = self.obs
        if self.requested_mode != 'auto':
            obs.mode, obs.mode_reason = self.requested_mode, '--mode'
        elif msg.command_requested:
            obs.mode, obs.mode_reason = 'lockstep', 'auto: command_requested seen'
        else:
            self._quiet_run += 1
            if self._quiet_run > self.timing.decimation:
                obs.mode = 'realtime'
                obs.mode_reason = (f'auto: {self._quiet_run} states without '
                                   'command_requested')

    # --- lockstep -----------------------------------------------------------------------
    def _command(self, step: int, force: float, stamp=None) -> None:
        msg = COMMAND.msg_class()()
        if stamp is not None:
            msg.header.stamp = stamp
        msg.step = step
        msg.force = force
        self.command_pub.publish(msg)

    def _on_request(self, msg) -> None:
        obs = self.obs
        index = len(obs.states) - 1
        if obs.answers and obs.answers[-1].step == msg.step:
            # a request we answered came again: answer it the same way (as the controller)
            obs.repeated_answers += 1
            self._command(msg.step, obs.answers[-1].force, msg.header.stamp)
            return
        if not obs.answers and index > 0 and obs.states[index - 1][1].step == msg.step:
            obs.resent_requests += 1      # re-sent before our first answer: documented
        if self._probing is not None:
            return                         # the plant advanced during the probe; analysed
        now = time.monotonic()
        if self._window_end is None:
            self._window_end = now + self.duration
            self._half = now + self.duration / 2
        if now >= self._window_end:
            self._finished = True
            return
        if obs.probe is None and now >= self._half:
            self._start_probe(msg, index)
            return
        self._answer(msg, index)

    def _answer(self, msg, index: int) -> None:
        force = FORCES[0] if time.monotonic() < self._half else FORCES[1]
        self.obs.answers.append(Answer(msg.step, force, index))
        self._command(msg.step, force, msg.header.stamp)

    def _start_probe(self, msg, index: int) -> None:
        wrong = [msg.step + 1, msg.step + self.timing.decimation]
        if msg.step >= self.timing.decimation:
            wrong.append(msg.step - self.timing.decimation)
        for step in wrong:
            self._command(step, WRONG_STEP_FORCE, msg.header.stamp)
        wait = min(PROBE_WAIT_S, 0.3 * self.timing.lockstep_timeout)
        self.obs.probe = dict(step=msg.step, wrong_steps=wrong, wait_s=wait, index=index,
                              states_before=len(self.obs.states))
        self._probing = (msg, index, time.monotonic() + wait)

    def _end_probe(self) -> None:
        msg, index, _ = self._probing
        probe = self.obs.probe
        advanced = [m.step for _, m in self.obs.states[probe['states_before']:]]
        probe['states_during_wait'] = advanced
        self._probing = None
        self._answer(msg, index)

    def run_lockstep(self, timeout: float) -> None:
        """Answer requests for the window (one probe mid-way), then collect the tail."""
        deadline = time.monotonic() + timeout
        while not self._finished:
            self.executor_.spin_once(timeout_sec=0.005)
            now = time.monotonic()
            if self._probing is not None and now >= self._probing[2]:
                self._end_probe()
            if self._window_end is None and now > deadline:
                return                     # no request ever came
            if self._window_end is not None and now > self._window_end + timeout:
                return                     # the plant stopped answering
        # the states of the last answer
        self.spin_for(0.5, lambda: self._last_answer_complete())

    def _last_answer_complete(self) -> bool:
        obs = self.obs
        if not obs.answers:
            return True
        return any(m.command_requested and m.step > obs.answers[-1].step
                   for _, m in obs.states[obs.answers[-1].index + 1:])

    # --- realtime ----------------------------------------------------------------------
    def run_realtime(self) -> None:
        """Command FORCES[0], then FORCES[1], at the control rate over the window."""
        obs = self.obs
        start = time.time_ns()
        half = start + int(self.duration / 2 * 1e9)
        end = start + int(self.duration * 1e9)
        obs.window = (start, end)

        def publish():
            force = FORCES[0] if time.time_ns() < half else FORCES[1]
            if force != self._target:
                obs.switches.append((time.time_ns(), force))
                self._target = force
            latest = obs.states[-1][1]
            self._command(latest.step, force, latest.header.stamp)

        publish()
        timer = self.create_timer(self.timing.control_period_s, publish)
        self.spin_for(self.duration)
        self.destroy_timer(timer)
        self.stop_force()
        self.spin_for(0.2)

    def stop_force(self) -> None:
        """Realtime: command 0 and give the middleware a moment to deliver it."""
        if self.obs.mode == 'realtime' and self._target is not None:
            latest = self.obs.states[-1][1]
            self._command(latest.step, 0.0, latest.header.stamp)
            self._target = 0.0
            wait_for_all_acked(self.command_pub, STOP_ACK_S)
