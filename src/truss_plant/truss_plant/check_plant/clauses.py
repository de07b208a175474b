"""The clauses of the plant check: each a verdict on an observation and the plant's timing.

Each is computed from an :class:`~truss_plant.check_plant.observe.Observation` and the
plant's :class:`~truss_plant.check_plant.observe.Timing`.

The time mode is the one the observation decided (``obs.mode``): every clause uses it, the
stamps' time base included; the parameter file's ``time_mode`` is only reported beside it.
"""

from dataclasses import dataclass
import math
from typing import List, Optional

import numpy as np

from truss_plant.check_plant.observe import FORCES, Observation, Timing
from truss_runtime.contract import COMMAND, STATE, stamp_to_ns

FORCE_TOLERANCE = 1e-9          # realtime: |force - commanded|
TAU_RTOL = 1e-9                 # tau == step * h
STAMP_TOL_NS = 1000             # stamp == tau * seconds_per_tau
STAMP_WALL_TOL_NS = 20_000_000  # realtime on wall time: stamp vs the writer's source timestamp
RATE_RTOL = 0.02
RESPONSE_CONTROL_PERIODS = 3    # realtime: the force must show within this many periods
CLAUSE_NAMES = ('topic types', 'qos', 'rate', 'jitter', 'monotonic', 'command response',
                'handshake')


@dataclass
class Clause:
    """One contract clause: name, verdict, what was measured and what is required."""

    name: str
    passed: bool
    measured: str
    requirement: str
    note: str = ''


def percentile(values: List[float], q: float) -> float:
    """Return the q-th percentile (0..100) of ``values`` (nan if there are none)."""
    return float(np.percentile(values, q)) if len(values) else math.nan


def qos_name(policy) -> str:
    """Return the name of a QoS policy value ('RELIABLE', 'VOLATILE', ...)."""
    return getattr(policy, 'name', str(policy))


def node_names(infos: list) -> str:
    """Return the fully qualified node names of endpoint infos, sorted ('-' for none)."""
    return ', '.join(sorted({(i.node_namespace.rstrip('/') + '/' + i.node_name)
                             for i in infos})) or '-'


def clause_types(state_pubs: list, command_subs: list, namespace: str = '/') -> Clause:
    """Clause 1: topic types and endpoints (the contract's topics in ``namespace``)."""
    state_topic, command_topic = STATE.resolve(namespace), COMMAND.resolve(namespace)
    state_types = sorted({i.topic_type for i in state_pubs})
    good_subs = [i for i in command_subs if i.topic_type == COMMAND.type_name]
    sub_types = sorted({i.topic_type for i in command_subs})
    ok = state_types == [STATE.type_name] and bool(good_subs)
    measured = (f"{state_topic}: {', '.join(state_types) or 'no publisher'} "
                f'({len(state_pubs)} publisher(s): {node_names(state_pubs)}); '
                f"{command_topic}: {', '.join(sub_types) or 'no subscriber'} "
                f'({len(command_subs)} subscriber(s): {node_names(command_subs)})')
    return Clause('topic types', ok, measured,
                  f'{state_topic} exactly {STATE.type_name} with >= 1 publisher; '
                  f'{command_topic} a {COMMAND.type_name} subscriber')


def clause_qos(state_pubs: list, command_subs: list) -> Clause:
    """Clause 2: reliability and durability of the plant's endpoints."""
    pubs = [(node_names([i]), qos_name(i.qos_profile.reliability),
             qos_name(i.qos_profile.durability)) for i in state_pubs]
    subs = [(node_names([i]), qos_name(i.qos_profile.reliability))
            for i in command_subs if i.topic_type == COMMAND.type_name]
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


def stamp_basis(obs: Observation) -> str:
    """Return the time base of the states' stamps, 'simulation' or 'wall'.

    'simulation': stamp == tau seconds_per_tau; 'wall': the node clock in wall time, stamp ==
    the writer's source timestamp. In the observed time mode: lockstep is simulation time; in
    realtime the first state with a source timestamp tells.
    """
    if obs.mode != 'realtime':
        return 'simulation'
    for (_, m), sent in zip(obs.states, obs.sent):
        if sent:
            near_wall = abs(stamp_to_ns(m.header.stamp) - sent) <= STAMP_WALL_TOL_NS
            return 'wall' if near_wall else 'simulation'
    return 'simulation'


def clause_monotonic(obs: Observation, timing: Timing) -> Clause:
    """Clause 5: step, stamp and tau of consecutive states; the stamps' time base."""
    problems = []
    basis = stamp_basis(obs)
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
    """Return the received states without the documented re-sends of the first request.

    A request may be sent again before it was answered for the first time.
    """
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


def no_plant_report(reason: str, namespace: str = '/') -> List[Clause]:
    """Every clause failed: there was nothing to check."""
    return [Clause(n, False, reason, 'a plant publishing ' + STATE.resolve(namespace))
            for n in CLAUSE_NAMES]
