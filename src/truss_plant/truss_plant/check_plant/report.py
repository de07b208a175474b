"""The plant check's report: one block of text per clause, or the same as JSON data."""

from dataclasses import asdict
from typing import List

from truss_plant.check_plant.clauses import Clause
from truss_plant.check_plant.observe import Observation, Timing


def format_report(obs: Observation, timing: Timing, clauses: List[Clause]) -> str:
    """Human-readable report, one block per clause (the namespace when not the default)."""
    lines = [f'check_plant: mode {obs.mode or "?"}'
             + (f' ({obs.mode_reason})' if obs.mode_reason else '')
             + (f'; namespace {obs.namespace}' if obs.namespace != '/' else '')
             + f'; h = {timing.h:.6g} tau, decimation {timing.decimation}, seconds_per_tau '
             f'{timing.seconds_per_tau:g} (period {timing.period_s * 1e3:.6g} ms); '
             f'{len(obs.states)} states received']
    if obs.mode and obs.mode != timing.time_mode:
        lines.append(f'note: the parameter file says time_mode {timing.time_mode}; the '
                     f'clauses use the observed {obs.mode}')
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
    """Return the report as JSON data.

    Keys: passed, mode, mode_reason, namespace, states_received, timing, clauses.
    """
    return dict(passed=all(c.passed for c in clauses), mode=obs.mode,
                mode_reason=obs.mode_reason, namespace=obs.namespace,
                states_received=len(obs.states), timing=asdict(timing),
                clauses=[asdict(c) for c in clauses])
