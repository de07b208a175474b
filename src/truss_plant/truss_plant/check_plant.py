"""The plant checker: conformance of the plant side of the controller/plant contract
(``scripts/check_plant`` is the command).

Checks whatever node publishes ``/truss/state`` right now (the simulated plant or a hardware
driver) against the topic contract of the README. The check stands in for the controller:
it subscribes to the states and publishes ForceCommands, so NO CONTROLLER MAY RUN AT THE
SAME TIME (the check refuses to start when another node publishes ``/truss/force_command``).
The timing (omega, plant_rate_factor, control_rate_factor, seconds_per_tau, time_mode,
lockstep_timeout) is read from the plant's parameter file. Clauses:

1. topic types: ``/truss/state`` has exactly the type truss_msgs/msg/TrussState and >= 1
   publisher; ``/truss/force_command`` has a truss_msgs/msg/ForceCommand subscriber.
2. qos: the state publisher is reliable and volatile; the command subscriber reliable.
3. rate: realtime: the measured state rate is within 2 % of 1/(h seconds_per_tau);
   lockstep: every answered request is followed by exactly ``decimation`` states.
4. jitter (realtime): p99 of |inter-arrival - period| below the bound (``--max-jitter-us``,
   default half a period); not applicable in lockstep.
5. monotonic: steps increase by exactly 1, stamps strictly increase, tau == step h
   (1e-9 relative), and the stamp follows the time base (docs/interface.md): lockstep
   stamp == tau seconds_per_tau (1 us); realtime the plant's node clock at publication:
   wall time (within 20 ms of the writer's source timestamp) or, for a plant on simulation
   time (use_sim_time, its own /clock), tau seconds_per_tau (1 us), told by the first state.
6. command response: the check commands 0.01 for the first half of the window and 0.02 for
   the second; lockstep: the ``force`` of the states after each answer equals the commanded
   force exactly; realtime: it shows (|force - commanded| < 1e-9) within 3 control periods
   and stays. Realtime: the check commands 0 when it ends.
7. handshake: lockstep: each answered request leads to the next request exactly
   ``decimation`` steps later; commands with a wrong step index (sent mid-run, well within
   lockstep_timeout) do not advance the plant, the correct answer then does. Realtime:
   command_requested is never set.

:func:`run_check` runs the check on a :class:`PlantChecker` node in a context of its own,
:func:`format_report` and :func:`json_report` tell the result.
"""

from dataclasses import asdict, dataclass, field
import math
import time
from typing import List, Optional, Tuple

import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from truss_runtime import param_files

from truss_plant.core.model import PLANT_PARAMS, PlantConfig, decimation
from truss_plant.parameters import PLANT_NODE, PLANT_NODE_PARAMS
from truss_runtime.params import pick, validate
from truss_runtime.contract import stamp_to_ns

STATE_TOPIC = '/truss/state'
COMMAND_TOPIC = '/truss/force_command'
STATE_TYPE = 'truss_msgs/msg/TrussState'
COMMAND_TYPE = 'truss_msgs/msg/ForceCommand'

FORCES = (0.01, 0.02)           # commanded in the first and the second half of the window
WRONG_STEP_FORCE = -0.01        # carried by the wrong-step commands of the handshake clause
FORCE_TOLERANCE = 1e-9          # realtime: |force - commanded|
TAU_RTOL = 1e-9                 # tau == step * h
STAMP_TOL_NS = 1000             # stamp == tau * seconds_per_tau
STAMP_WALL_TOL_NS = 20_000_000  # realtime on wall time: stamp vs the writer's source timestamp
RATE_RTOL = 0.02
RESPONSE_CONTROL_PERIODS = 3    # realtime: the force must show within this many periods
SETTLE_S = 0.3                  # discovery settle after the plant appeared
PROBE_WAIT_S = 0.3              # lockstep: wait after a wrong-step command (capped below)

# The controller's QoS (truss_runtime.contract.LOOP_QOS), written out here so that the
# check states the contract itself instead of importing what it checks.
RELIABLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
# for a plant whose publisher is best effort (a reliable reader would never match it)
BEST_EFFORT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                             reliability=ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.VOLATILE)


class UsageError(ValueError):
    """The check cannot run as asked (options, parameter file, a controller running)."""


@dataclass
class Clause:
    """One contract clause: name, verdict, what was measured and what is required."""

    name: str
    passed: bool
    measured: str
    requirement: str
    note: str = ''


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


def percentile(values: List[float], q: float) -> float:
    """The q-th percentile (0..100) of ``values`` (nan if there are none)."""
    return float(np.percentile(values, q)) if len(values) else math.nan


@dataclass
class Answer:
    """A lockstep request the check answered."""

    step: int
    force: float
    index: int                  # index in ``states`` of the request state


@dataclass
class Observation:
    """Everything the check saw; the clauses are computed from it."""

    mode: str = ''
    mode_reason: str = ''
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
        self.obs = Observation()
        self.command_pub = self.create_publisher(_msgs().ForceCommand, COMMAND_TOPIC,
                                                 RELIABLE_QOS)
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
            return self.others(self.get_publishers_info_by_topic(STATE_TOPIC))

        found = self.spin_for(timeout, lambda: bool(state_pubs()))
        # the plant's other endpoints and any controller show up within the settle time
        self.spin_for(SETTLE_S)
        controllers = self.others(self.get_publishers_info_by_topic(COMMAND_TOPIC))
        if not found:
            return [], [], controllers
        self.spin_for(1.0, lambda: bool(self.others(
            self.get_subscriptions_info_by_topic(COMMAND_TOPIC))))

        def names_known():
            # an endpoint can be discovered before the name of its node
            infos = (self.get_publishers_info_by_topic(STATE_TOPIC)
                     + self.get_subscriptions_info_by_topic(COMMAND_TOPIC)
                     + self.get_publishers_info_by_topic(COMMAND_TOPIC))
            return not any(i.node_name.startswith('_NODE_NAME_UNKNOWN') for i in infos)

        self.spin_for(1.0, names_known)
        controllers = self.others(self.get_publishers_info_by_topic(COMMAND_TOPIC))
        return (state_pubs(), self.others(self.get_subscriptions_info_by_topic(COMMAND_TOPIC)),
                controllers)

    def subscribe(self, reliable: bool) -> None:
        """Subscribe to the states, reliable unless the plant only offers best effort."""
        self.subscription = self.create_subscription(
            _msgs().TrussState, STATE_TOPIC, self._on_state,
            RELIABLE_QOS if reliable else BEST_EFFORT_QOS)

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
        msg = _msgs().ForceCommand()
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
            self.command_pub.wait_for_all_acked(Duration(seconds=0.5))


def _msgs():
    """truss_msgs.msg, imported late so that --help works without the overlay."""
    import truss_msgs.msg
    return truss_msgs.msg


def _qos_name(policy) -> str:
    return getattr(policy, 'name', str(policy))


# --- clauses ---------------------------------------------------------------------------
def clause_types(state_pubs: list, command_subs: list) -> Clause:
    """Clause 1: topic types and endpoints."""
    state_types = sorted({i.topic_type for i in state_pubs})
    good_subs = [i for i in command_subs if i.topic_type == COMMAND_TYPE]
    sub_types = sorted({i.topic_type for i in command_subs})
    ok = state_types == [STATE_TYPE] and bool(good_subs)
    measured = (f"{STATE_TOPIC}: {', '.join(state_types) or 'no publisher'} "
                f'({len(state_pubs)} publisher(s): {_nodes(state_pubs)}); '
                f"{COMMAND_TOPIC}: {', '.join(sub_types) or 'no subscriber'} "
                f'({len(command_subs)} subscriber(s): {_nodes(command_subs)})')
    return Clause('topic types', ok, measured,
                  f'{STATE_TOPIC} exactly {STATE_TYPE} with >= 1 publisher; '
                  f'{COMMAND_TOPIC} a {COMMAND_TYPE} subscriber')


def _nodes(infos: list) -> str:
    return ', '.join(sorted({(i.node_namespace.rstrip('/') + '/' + i.node_name)
                             for i in infos})) or '-'


def clause_qos(state_pubs: list, command_subs: list) -> Clause:
    """Clause 2: reliability and durability of the plant's endpoints."""
    pubs = [(_nodes([i]), _qos_name(i.qos_profile.reliability),
             _qos_name(i.qos_profile.durability)) for i in state_pubs]
    subs = [(_nodes([i]), _qos_name(i.qos_profile.reliability))
            for i in command_subs if i.topic_type == COMMAND_TYPE]
    ok = (bool(pubs) and bool(subs)
          and all(r == 'RELIABLE' and d == 'VOLATILE' for _, r, d in pubs)
          and all(r == 'RELIABLE' for _, r in subs))
    measured = ('state publisher ' + ('; '.join(f'{n}: {r}, {d}' for n, r, d in pubs) or '-')
                + '; command subscriber ' + ('; '.join(f'{n}: {r}' for n, r in subs) or '-'))
    return Clause('qos', ok, measured, 'state publisher RELIABLE and VOLATILE; command '
                  'subscriber RELIABLE')


def clause_rate(obs: Observation, timing: Timing) -> Clause:
    """Clause 3: realtime state rate, or states per answered lockstep request."""
    if obs.mode == 'lockstep':
        counts = _states_per_answer(obs)
        complete = [c for c in counts if c is not None]
        ok = bool(counts) and all(c == timing.decimation for c in counts)
        measured = (f'{len(counts)} answered requests: states until the next request '
                    + (f'{min(complete)}..{max(complete)}' if complete else '-')
                    + (f', {counts.count(None)} never followed by a request'
                       if None in counts else ''))
        return Clause('rate', ok, measured,
                      f'exactly decimation = {timing.decimation} states per answered request')
    nominal = 1.0 / timing.period_s
    t = _window_arrivals(obs)
    if len(t) < 2:
        return Clause('rate', False, f'{len(t)} states in the window',
                      f'{nominal:.6g} Hz +- {RATE_RTOL:.0%}')
    rate = (len(t) - 1) / ((t[-1] - t[0]) * 1e-9)
    return Clause('rate', abs(rate / nominal - 1.0) <= RATE_RTOL,
                  f'{rate:.6g} Hz ({len(t)} states, {(rate / nominal - 1.0):+.2%})',
                  f'{nominal:.6g} Hz +- {RATE_RTOL:.0%} (1/(h seconds_per_tau))')


def _window_arrivals(obs: Observation) -> List[int]:
    start, end = obs.window
    return [a for a, _ in obs.states if start <= a < end]


def _states_per_answer(obs: Observation) -> List[Optional[int]]:
    """States received after each answer up to and including the next request."""
    counts = []
    for answer in obs.answers:
        n = 0
        found = False
        for _, m in obs.states[answer.index + 1:]:
            if m.step == answer.step and m.command_requested:
                continue                       # our request, re-sent
            n += 1
            if m.command_requested:
                found = True
                break
        counts.append(n if found else None)
    return counts


def clause_jitter(obs: Observation, timing: Timing, max_jitter_us: Optional[float]) -> Clause:
    """Clause 4: p99 of |inter-arrival - period| (realtime only)."""
    period_us = timing.period_s * 1e6
    limit = max_jitter_us if max_jitter_us is not None else period_us / 2
    requirement = f'p99 |inter-arrival - {period_us:.6g} us| < {limit:.6g} us'
    if obs.mode == 'lockstep':
        return Clause('jitter', True, 'n/a', requirement + ' (realtime only)', note='n/a')
    t = _window_arrivals(obs)
    dev = [abs((b - a) * 1e-3 - period_us) for a, b in zip(t, t[1:])]
    if not dev:
        return Clause('jitter', False, f'{len(t)} states in the window', requirement)
    p99 = percentile(dev, 99)
    start, end = obs.window
    sent = [s for (a, _), s in zip(obs.states, obs.sent) if start <= a < end and s]
    sent_dev = [abs((b - a) * 1e-3 - period_us) for a, b in zip(sent, sent[1:])]
    # the publisher's own timestamps tell the plant's timing from the transport's
    source = (f'; by source timestamp p99 {percentile(sent_dev, 99):.6g} us'
              if len(sent_dev) == len(dev) else '')
    return Clause('jitter', p99 < limit,
                  f'p99 {p99:.6g} us, p50 {percentile(dev, 50):.6g} us, max {max(dev):.6g} us '
                  f'over {len(dev)} intervals{source}', requirement)


def stamp_basis(obs: Observation, timing: Timing) -> str:
    """'simulation' (stamp == tau seconds_per_tau) or 'wall' (the node clock in wall time:
    stamp == the writer's source timestamp), the time base of the states' stamps: lockstep
    is simulation time; in realtime the first state with a source timestamp tells."""
    if timing.time_mode != 'realtime':
        return 'simulation'
    for (_, m), sent in zip(obs.states, obs.sent):
        if sent:
            near_wall = abs(stamp_to_ns(m.header.stamp) - sent) <= STAMP_WALL_TOL_NS
            return 'wall' if near_wall else 'simulation'
    return 'simulation'


def clause_monotonic(obs: Observation, timing: Timing) -> Clause:
    """Clause 5: step, stamp and tau of consecutive states; the stamps' time base."""
    problems = []
    basis = stamp_basis(obs, timing)
    if basis == 'wall':
        states = [m for _, m in obs.states]
        sent_ns = list(obs.sent)
    else:
        states = _without_resent(obs)
        sent_ns = [0] * len(states)
    counts = dict(step=0, stamp=0, tau=0, stamp_tau=0)
    worst_tau = worst_stamp = 0.0
    prev = None
    for m, sent in zip(states, sent_ns):
        if prev is not None:
            if m.step != prev.step + 1:
                counts['step'] += 1
                _first(problems, f'step {prev.step} followed by {m.step}')
            if stamp_to_ns(m.header.stamp) <= stamp_to_ns(prev.header.stamp):
                counts['stamp'] += 1
                _first(problems, f'stamp not increasing at step {m.step}')
        expected_tau = m.step * timing.h
        err_tau = abs(m.tau - expected_tau)
        worst_tau = max(worst_tau, err_tau / max(abs(expected_tau), timing.h))
        if err_tau > TAU_RTOL * abs(expected_tau):
            counts['tau'] += 1
            _first(problems, f'step {m.step}: tau {m.tau!r}, step h = {expected_tau!r}')
        if basis == 'wall':
            err_stamp = abs(stamp_to_ns(m.header.stamp) - sent) if sent else 0
            tolerance = STAMP_WALL_TOL_NS
            what = 'the source timestamp'
        else:
            err_stamp = abs(stamp_to_ns(m.header.stamp) - m.tau * timing.seconds_per_tau * 1e9)
            tolerance = STAMP_TOL_NS
            what = 'tau seconds_per_tau'
        worst_stamp = max(worst_stamp, err_stamp)
        if err_stamp > tolerance:
            counts['stamp_tau'] += 1
            _first(problems, f'step {m.step}: stamp off {what} by {err_stamp * 1e-3:.6g} us')
        prev = m
    ok = bool(states) and not any(counts.values())
    measured = (f'{len(states)} states'
                + (f' (steps {states[0].step}..{states[-1].step})' if states else '')
                + f": {counts['step']} step gaps/repeats, {counts['stamp']} non-increasing "
                f"stamps, {counts['tau']} tau != step h (worst rel {worst_tau:.2g}), "
                f"{counts['stamp_tau']} stamps off {basis} time (worst "
                f'{worst_stamp * 1e-3:.3g} us)'
                + (f'; first: {problems[0]}' if problems else ''))
    note = (f'{obs.resent_requests} request(s) re-sent before the first answer (allowed)'
            if obs.resent_requests else '')
    stamp_rule = (f'stamp == source timestamp ({STAMP_WALL_TOL_NS / 1e6:g} ms, wall time)'
                  if basis == 'wall' else
                  f'stamp == tau seconds_per_tau ({STAMP_TOL_NS / 1000:g} us)')
    return Clause('monotonic', ok, measured,
                  f'step +1, stamp increasing, tau == step h ({TAU_RTOL:g} rel), '
                  + stamp_rule, note)


def _first(problems: list, text: str) -> None:
    if not problems:
        problems.append(text)


def _without_resent(obs: Observation) -> list:
    """The received states without the documented re-sends of a request before it was
    answered for the first time."""
    first_answer = obs.answers[0].index if obs.answers else len(obs.states)
    result = []
    for i, (_, m) in enumerate(obs.states):
        if (result and i <= first_answer and m.step == result[-1].step and m.command_requested
                and result[-1].command_requested and m.tau == result[-1].tau
                and m.x == result[-1].x and m.x_dot == result[-1].x_dot):
            continue
        result.append(m)
    return result


def clause_response(obs: Observation, timing: Timing) -> Clause:
    """Clause 6: the commanded force shows in the states' ``force`` field."""
    if obs.mode == 'lockstep':
        mismatches = []
        checked = 0
        for answer in obs.answers:
            following = [m for _, m in obs.states[answer.index + 1:]
                         if m.step > answer.step][:timing.decimation]
            for m in following:
                checked += 1
                if m.force != answer.force:
                    mismatches.append((m.step, m.force, answer.force))
            if len(following) < timing.decimation:
                mismatches.append((answer.step, None, answer.force))
        forces = sorted({a.force for a in obs.answers})
        ok = bool(obs.answers) and not mismatches and len(forces) == len(FORCES)
        measured = (f"{len(obs.answers)} answers with force {', '.join(map(repr, forces))}; "
                    f'{checked} states checked, {len(mismatches)} mismatches')
        if mismatches:
            step, got, want = mismatches[0]
            measured += (f'; first: step {step} force {got!r}, commanded {want!r}' if got
                         is not None else f'; first: answer to step {step} had < '
                         f'{timing.decimation} states after it')
        return Clause('command response', ok, measured,
                      f'force == commanded exactly in the {timing.decimation} states after '
                      'each answer; both forces of the window commanded')
    limit_s = RESPONSE_CONTROL_PERIODS * timing.control_period_s
    results = []
    ok = len(obs.switches) == len(FORCES)
    for i, (t_switch, force) in enumerate(obs.switches):
        t_next = obs.switches[i + 1][0] if i + 1 < len(obs.switches) else obs.window[1]
        after = [(a, m) for a, m in obs.states if t_switch <= a < t_next]
        shown = next((k for k, (_, m) in enumerate(after)
                      if abs(m.force - force) < FORCE_TOLERANCE), None)
        if shown is None:
            ok = False
            results.append(f'{force!r}: never shown in {len(after)} states')
            continue
        delay = (after[shown][0] - t_switch) * 1e-9
        later = [m.force for _, m in after[shown:] if abs(m.force - force) >= FORCE_TOLERANCE]
        ok = ok and delay <= limit_s and not later
        results.append(f'{force!r}: shown after {delay * 1e3:.3g} ms '
                       f'({delay / timing.control_period_s:.2f} control periods)'
                       + (f', then {len(later)} states with another force' if later else ''))
    return Clause('command response', ok, '; '.join(results) or 'no command sent',
                  f'|force - commanded| < {FORCE_TOLERANCE:g} within '
                  f'{RESPONSE_CONTROL_PERIODS} control periods ({limit_s * 1e3:.3g} ms), '
                  'then held')


def clause_handshake(obs: Observation, timing: Timing) -> Clause:
    """Clause 7: lockstep request spacing and wrong-step commands."""
    if obs.mode != 'lockstep':
        requested = sum(1 for _, m in obs.states if m.command_requested)
        return Clause('handshake', requested == 0,
                      f'n/a (realtime); command_requested set in {requested} of '
                      f'{len(obs.states)} states', 'realtime: command_requested never set',
                      note='n/a')
    problems = []
    spaced = 0
    for answer in obs.answers:
        nxt = next((m.step for _, m in obs.states[answer.index + 1:]
                    if m.command_requested and m.step != answer.step), None)
        if nxt is None:
            problems.append(f'no request after the answer to step {answer.step}')
        elif nxt != answer.step + timing.decimation:
            problems.append(f'request {answer.step} answered, next request {nxt}')
        else:
            spaced += 1
    probe = obs.probe
    if probe is None:
        probe_text = 'wrong-step commands not sent (window too short)'
        problems.append(probe_text)
    else:
        moved = probe.get('states_during_wait', [])
        probe_text = (f"wrong steps {probe['wrong_steps']} at request {probe['step']}: "
                      f"{len(moved)} states within {probe['wait_s']:g} s")
        if moved:
            problems.append(f'the plant advanced after wrong-step commands (steps {moved[:5]})')
    ok = bool(obs.answers) and not problems
    measured = (f'{spaced} of {len(obs.answers)} answers: next request {timing.decimation} '
                f'steps later; {probe_text}')
    if problems:
        measured += f'; first problem: {problems[0]}'
    note = (f'{obs.repeated_answers} answered request(s) came again'
            if obs.repeated_answers else '')
    return Clause('handshake', ok, measured,
                  f'next request exactly {timing.decimation} steps after each answer; a '
                  'wrong-step command does not advance the plant', note)


def no_plant_report(reason: str) -> List[Clause]:
    """Every clause failed: there was nothing to check."""
    names = ('topic types', 'qos', 'rate', 'jitter', 'monotonic', 'command response',
             'handshake')
    return [Clause(n, False, reason, 'a plant publishing ' + STATE_TOPIC) for n in names]


# --- running ---------------------------------------------------------------------------
def run_check(timing: Timing, mode: str = 'auto', duration: float = 5.0, timeout: float = 10.0,
              max_jitter_us: Optional[float] = None) -> Tuple[Observation, List[Clause]]:
    """Init a private context, run the check, return the observation and the clauses.

    ``mode``: 'auto' (lockstep if a received state has command_requested), 'lockstep' or
    'realtime'; ``duration``: the observation window (s); ``timeout``: seconds to wait for a
    plant and its first states; ``max_jitter_us``: realtime bound on p99 |inter-arrival -
    period| (None: half a period). Raises UsageError when a controller publishes commands.
    """
    context = rclpy.Context()
    rclpy.init(context=context, args=['check_plant'],
               signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = PlantChecker(context, timing, mode, duration)
        state_pubs, command_subs, controllers = node.discover(timeout)
        if controllers:
            raise UsageError(f'{_nodes(controllers)} publishes {COMMAND_TOPIC}: stop the '
                             'controller first, the check stands in for it')
        obs = node.obs
        if not state_pubs:
            return obs, no_plant_report(f'no publisher on {STATE_TOPIC} within '
                                        f'{timeout:g} s')
        clauses = [clause_types(state_pubs, command_subs), clause_qos(state_pubs, command_subs)]
        if not any(i.topic_type == STATE_TYPE for i in state_pubs):
            return obs, clauses + no_plant_report(f'{STATE_TOPIC} is not {STATE_TYPE}')[2:]
        reliable = all(_qos_name(i.qos_profile.reliability) == 'RELIABLE' for i in state_pubs)
        node.subscribe(reliable)
        if not node.spin_for(timeout, lambda: bool(obs.mode)):
            reason = (f'{len(obs.states)} states within {timeout:g} s' if obs.states else
                      f'no state received within {timeout:g} s')
            return obs, clauses + no_plant_report(reason)[2:]
        try:
            if obs.mode == 'lockstep':
                node.run_lockstep(timeout)
            else:
                node.run_realtime()
        except KeyboardInterrupt:
            node.stop_force()
            raise
        controllers = node.others(node.get_publishers_info_by_topic(COMMAND_TOPIC))
        if controllers:
            raise UsageError(f'{_nodes(controllers)} published {COMMAND_TOPIC} during the '
                             'check, which is therefore void: stop the controller first')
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


def format_report(obs: Observation, timing: Timing, clauses: List[Clause]) -> str:
    """Human-readable report, one block per clause."""
    lines = [f'check_plant: mode {obs.mode or "?"}'
             + (f' ({obs.mode_reason})' if obs.mode_reason else '')
             + f'; h = {timing.h:.6g} tau, decimation {timing.decimation}, seconds_per_tau '
             f'{timing.seconds_per_tau:g} (period {timing.period_s * 1e3:.6g} ms); '
             f'{len(obs.states)} states received']
    if obs.mode and obs.mode != timing.time_mode:
        lines.append(f'note: the parameter file says time_mode {timing.time_mode}')
    width = max(len(c.name) for c in clauses)
    for c in clauses:
        lines.append(f"{'PASS' if c.passed else 'FAIL'}  {c.name:<{width}}  {c.measured}")
        lines.append(f"      {'':<{width}}  required: {c.requirement}"
                     + (f' [{c.note}]' if c.note else ''))
    failed = [c.name for c in clauses if not c.passed]
    lines.append('result: ' + ('PASS (all clauses)' if not failed else
                               f"FAIL ({len(failed)} of {len(clauses)}: {', '.join(failed)})"))
    return '\n'.join(lines)


def json_report(obs: Observation, timing: Timing, clauses: List[Clause]) -> dict:
    """The report as JSON data: verdict, mode, states received, timing and every clause."""
    return dict(passed=all(c.passed for c in clauses), mode=obs.mode,
                mode_reason=obs.mode_reason, states_received=len(obs.states),
                timing=asdict(timing), clauses=[asdict(c) for c in clauses])
