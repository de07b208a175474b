"""Each law's main gain, and the search that matches it to a force budget.

:data:`MAIN_GAINS` names, per law, the one gain a comparison turns (:class:`MainGain`): lambda
for the FL family, the switching gain kappa for the sliding-mode laws, k_p for PID (with
k_d = 2 sqrt(k_p): the double root of s^2 + k_d s + k_p, critical damping if the truss were
a bare mass; its own stiffness and damping stay in this model-free loop). It lists laws that
may not be registered (``smc``, ``pid``, ``fuzzy_smc``): :func:`resolve_laws` takes those
that are.

:func:`match_gain` finds the main gain at which a law's rms force on one scenario (the paper
case) equals a budget: a scan of the gain range on a log grid, then bisection on log gain in
every bracket where the rms force crosses the budget, to a relative tolerance. Nothing here
imports rclpy.
"""

from dataclasses import dataclass
import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from fuzzy_fl_controller.core import batch
from fuzzy_fl_controller.core.controller import ControllerConfig, law_names
from truss_plant.core.model import PlantConfig

THEOREM_LAWS = ('fl', 'fuzzy', 'adaptive')   # the laws Theorem 1 speaks of
BUDGET_LAW = 'fl'                            # the force budget: FL's rms force, paper case
SCAN_POINTS = 13                             # log-spaced gains of the scan, ends included
MAX_BISECTIONS = 60


@dataclass(frozen=True)
class MainGain:
    """The gain of a law a comparison turns, over [low, high].

    ``param``: ``lambda`` or a law parameter ``LAW.PARAM``; ``coupled``: parameters set to
    2 sqrt(gain) with it (PID's k_d); ``matched``: whether the law is matched to the force
    budget (not FL, which sets it).
    """

    param: str
    symbol: str
    low: float
    high: float
    matched: bool = True
    coupled: Tuple[str, ...] = ()

    def overrides(self, gain) -> Dict[str, object]:
        """Return the ControllerBatch.from_config keywords of ``gain`` (a float or an array)."""
        out = {'lam' if self.param == 'lambda' else self.param: gain}
        out.update((p, 2.0 * np.sqrt(gain)) for p in self.coupled)
        return out

    def default(self, config: ControllerConfig) -> float:
        """Return the gain of ``config`` (the law's own default, or the parameter file's)."""
        return float(config.lam if self.param == 'lambda' else config.law_values[self.param])


MAIN_GAINS: Dict[str, Optional[MainGain]] = {
    'off': None,
    'fl': MainGain('lambda', 'λ', 0.05, 5.0, matched=False),
    'fuzzy': MainGain('lambda', 'λ', 0.05, 5.0),
    'adaptive': MainGain('lambda', 'λ', 0.05, 5.0),
    'smc': MainGain('smc.switching_gain', 'κ', 1e-3, 1.0),
    'pid': MainGain('pid.kp', 'k_p', 0.01, 10.0, coupled=('pid.kd',)),
    'fuzzy_smc': MainGain('fuzzy_smc.switching_gain', 'κ', 1e-3, 1.0),
}


def default_laws() -> List[str]:
    """Return the laws of MAIN_GAINS that are registered, in the table's order."""
    return [law for law in MAIN_GAINS if law in law_names()]


def resolve_laws(requested: Sequence[str], config: ControllerConfig) -> List[str]:
    """Return the laws to compare: ``requested``, or :func:`default_laws` if empty.

    Raises
    ------
    ValueError
        For a law that is not registered or named twice, a main gain (or coupled
        parameter) of the table that the registered law does not declare, or a main gain
        that is not > 0.
    """
    laws = list(requested) or default_laws()
    check_registered(laws)
    for law in laws:
        gain = MAIN_GAINS.get(law)
        for p in () if gain is None else (gain.param,) + gain.coupled:
            if p != 'lambda' and p not in config.law_values:
                raise ValueError(f"the main-gain table turns {p} of law '{law}', which the "
                                 'registered law does not declare')
        if gain is not None:
            value = config.lam if gain.param == 'lambda' else config.law_values[gain.param]
            if not value > 0.0:
                raise ValueError(f"the main gain {gain.param} of law '{law}' is {value:g}: "
                                 'the comparison searches it on a log scale around its '
                                 'value, which must be > 0')
    return laws


def check_registered(laws: Sequence[str]) -> None:
    """Raise ValueError for a law of ``laws`` that is not registered, or one named twice."""
    registered = law_names()
    for law in laws:
        if law not in registered:
            known = [k for k in MAIN_GAINS if k not in registered]
            raise ValueError(f"law '{law}' is not registered (registered: "
                             f"{', '.join(registered)})"
                             + (f"; the main-gain table also knows {', '.join(known)}, which "
                                'run once registered' if known else ''))
    if len(set(laws)) != len(laws):
        raise ValueError(f"a law is named twice in --laws {' '.join(laws)}")


def paper_runs(plant: PlantConfig, config: ControllerConfig, law: str,
               overrides: Dict[str, object], size: int, periods: float) -> batch.BatchResult:
    """Run the paper case (``plant``) ``size`` times under ``law`` with ``overrides``.

    The overrides are ControllerBatch.from_config keywords (arrays of shape (size,) or
    scalars); returns the result of :func:`batch.simulate_batch` with the Theorem 1 numbers.
    """
    plants = batch.PlantBatch.from_config(plant, size=size)
    ctls = batch.ControllerBatch.from_config(config, size=size, mode=[law] * size, **overrides)
    return batch.simulate_batch(plants, ctls, periods, theorem=True)


def paper_case_task(plant: PlantConfig, config: ControllerConfig, laws: Sequence[str],
                    periods: float) -> Dict[str, dict]:
    """Return {law: metrics} of the paper case under each law's defaults (BUDGET_LAW too)."""
    return {law: paper_runs(plant, config, law, {}, 1, periods).row(0)
            for law in dict.fromkeys((BUDGET_LAW,) + tuple(laws))}


def _point(g: float, m: Dict[str, np.ndarray], i: int, stage: str) -> dict:
    """Return the trace entry of run ``i`` of the metrics ``m`` at gain ``g``."""
    return {'gain': float(g), 'rms_force': float(m['rms_force'][i]),
            'max_abs_error': float(m['max_abs_error'][i]), 'diverged': bool(m['diverged'][i]),
            'stage': stage}


def match_gain(plant: PlantConfig, config: ControllerConfig, law: str, gain: MainGain,
               budget: float, periods: float, rtol: float) -> dict:
    """Find the main gain at which ``law``'s rms force on ``plant`` equals ``budget``.

    The scan: SCAN_POINTS gains log-spaced over [gain.low, gain.high] and the default gain,
    one run each (a diverged run's rms force counts as above any budget). A scan point within
    ``rtol`` of the budget (relative) is a root; each pair of neighbours whose rms forces lie
    on either side of the budget (neither within ``rtol``) is a bracket, bisected on log
    gain (the geometric mean) until the rms force is within ``rtol`` of the budget, at most
    MAX_BISECTIONS times: a bracket that shrinks to nothing without meeting the tolerance is
    a jump of the rms force across the budget, not a root. Of the roots the one nearest the
    default gain (in log) is taken.

    Returns
    -------
    dict
        ``param``, ``default``, ``budget``, ``rtol``, ``range``; ``reached`` (bool); ``gain``
        and the ``rms_force``, ``max_abs_error`` there (None when not reached); ``reason``
        (why not, else ''); ``roots`` (every bracket's outcome: ``reached``, ``gain``,
        ``bracket``); ``trace`` (every run: gain, rms force, max |e|, diverged, stage 'scan'
        or 'bisect').
    """
    default = gain.default(config)
    grid = np.union1d(np.geomspace(gain.low, gain.high, SCAN_POINTS), [default])
    m = paper_runs(plant, config, law, gain.overrides(grid), len(grid), periods).metrics
    scan = [_point(g, m, i, 'scan') for i, g in enumerate(grid)]
    trace = list(scan)

    def excess(p: dict) -> float:             # rms force above the budget (diverged: +inf)
        return math.inf if p['diverged'] else p['rms_force'] - budget

    def within(p: dict) -> bool:
        return not p['diverged'] and abs(p['rms_force'] / budget - 1.0) <= rtol

    roots = [_root(p, [p['gain'], p['gain']]) for p in scan if within(p)]
    for a, b in zip(scan[:-1], scan[1:]):
        if not (within(a) or within(b)) and np.sign(excess(a)) * np.sign(excess(b)) < 0:
            roots.append(_bisect(plant, config, law, gain, periods, a, b, excess, within,
                                 trace))
    found = [r for r in roots if r['reached']]
    out = {'param': gain.param, 'default': default, 'budget': budget, 'rtol': rtol,
           'range': [gain.low, gain.high], 'roots': roots, 'trace': trace}
    if found:
        best = min(found, key=lambda r: abs(math.log(r['gain'] / default)))
        return dict(out, reached=True, gain=best['gain'], rms_force=best['rms_force'],
                    max_abs_error=best['max_abs_error'], reason='')
    finite = [p['rms_force'] for p in scan if not p['diverged']]
    if roots:
        reason = ('the rms force jumps across the budget (between gains '
                  + ', '.join(f"{r['bracket'][0]:.6g} and {r['bracket'][1]:.6g}" for r in roots)
                  + ')')
    elif finite:
        reason = (f'the rms force stays within [{min(finite):.6g}, {max(finite):.6g}] over '
                  f'{gain.param} in [{gain.low:g}, {gain.high:g}]: the budget {budget:.6g} is '
                  'outside')
    else:
        reason = f'every run of the scan diverged ({gain.param} in [{gain.low:g}, {gain.high:g}])'
    return dict(out, reached=False, gain=None, rms_force=None, max_abs_error=None,
                reason=reason)


def _root(p: Optional[dict], bracket: List[float]) -> dict:
    """Return a root of the search: the run ``p`` within the tolerance, or None (a jump)."""
    if p is None:
        return {'reached': False, 'gain': None, 'bracket': bracket, 'rms_force': None,
                'max_abs_error': None}
    return {'reached': True, 'gain': p['gain'], 'bracket': bracket,
            'rms_force': p['rms_force'], 'max_abs_error': p['max_abs_error']}


def _bisect(plant, config, law, gain, periods, a, b, excess, within, trace) -> dict:
    """Bisect the bracket [a, b] (scan points) on log gain; the runs are added to ``trace``."""
    lo, hi = a, b
    for _ in range(MAX_BISECTIONS):
        g = math.sqrt(lo['gain'] * hi['gain'])
        if not lo['gain'] < g < hi['gain']:
            break
        m = paper_runs(plant, config, law, gain.overrides(np.array([g])), 1, periods).metrics
        mid = _point(g, m, 0, 'bisect')
        trace.append(mid)
        if within(mid):
            return _root(mid, [a['gain'], b['gain']])
        if np.sign(excess(mid)) == np.sign(excess(lo)):
            lo = mid
        else:
            hi = mid
    return _root(None, [lo['gain'], hi['gain']])
