"""Section 7, the control laws in the batch engine: ns per scenario-step, kernel and fallback.

For every registered law (:func:`~fuzzy_fl_controller.core.controller.law_names`: the
built-in ones and the installed plugins), the paper case in that mode: a law with a branch in
the compiled kernel (``ControlLaw.KERNEL``) over ``scenarios`` copies in one
``simulate_batch`` call, and the same law through the scalar core, scenario by scenario, over
``fallback_scenarios`` copies: what the batch engine runs for a law without a kernel branch.
For a built-in law that path is forced by calling
:func:`fuzzy_fl_controller.core.batch.scalar_reference` per scenario (``closed_loop.simulate``
and ``compute_metrics``, the work of the engine's per-scenario fallback ``_run_scalar``); a
plugin runs through ``simulate_batch`` itself, which takes the fallback. Reported per law:
ns per scenario-step of each path and ``fallback_over_kernel``, how much slower the fallback
is.
"""

from dataclasses import dataclass
from typing import Optional

from fuzzy_fl_controller.core import batch
from fuzzy_fl_controller.core.laws import registry
from truss_bench.common import best_of, fmt, paper_case

KEY = 'laws'
TITLE = '7. Control laws in the batch engine: kernel and fallback, ns per scenario-step'


@dataclass(frozen=True)
class Options:
    """What section 7 runs: run length, copies per kernel call and per fallback, best of."""

    periods: float = 40.0
    scenarios: int = 1000               # kernel: scenarios per simulate_batch call
    fallback_scenarios: int = 2         # fallback: scenarios run one by one
    repeat: int = 3


def _path(seconds: float, m: int, steps: int, how: str) -> dict:
    return {'how': how, 'scenarios': m, 'seconds': seconds,
            'ns_per_scenario_step': seconds / (m * steps) * 1e9}


def measure(name: str, opts: Options) -> dict:
    """Time law ``name`` in the paper case: its kernel branch (if any) and the fallback.

    Returns
    -------
    dict
        ``law``, ``kernel`` (None for a law without a kernel branch), ``fallback`` (each with
        how, scenarios, seconds, ns_per_scenario_step) and ``fallback_over_kernel`` (None
        without a kernel branch).
    """
    plant, cfg = paper_case(name)
    steps = plant.steps_for_periods(opts.periods)
    kernel: Optional[dict] = None
    if registry.law_class(name).KERNEL is not None:
        m = opts.scenarios
        plants = batch.PlantBatch.from_config(plant, size=m)
        ctls = batch.ControllerBatch.from_config(cfg, size=m)
        seconds = best_of(opts.repeat, lambda: batch.simulate_batch(plants, ctls, opts.periods))
        kernel = _path(seconds, m, steps, 'simulate_batch (compiled kernel)')
    m = opts.fallback_scenarios
    plants = batch.PlantBatch.from_config(plant, size=m)
    ctls = batch.ControllerBatch.from_config(cfg, size=m)
    if kernel is None:
        seconds = best_of(opts.repeat, lambda: batch.simulate_batch(plants, ctls, opts.periods))
        how = 'simulate_batch (no kernel branch: scenario by scenario)'
    else:
        seconds = best_of(opts.repeat, lambda: [batch.scalar_reference(plants, ctls, i,
                                                                       opts.periods)
                                                for i in range(m)])
        how = 'scalar_reference per scenario (the fallback, forced)'
    fallback = _path(seconds, m, steps, how)
    return {'law': name, 'kernel': kernel, 'fallback': fallback,
            'fallback_over_kernel': (None if kernel is None else
                                     fallback['ns_per_scenario_step']
                                     / kernel['ns_per_scenario_step'])}


def run(opts: Options) -> dict:
    """Measure every registered law (:func:`measure`), the kernel compiled or loaded first."""
    plant, cfg = paper_case('fuzzy')
    batch.simulate_batch(batch.PlantBatch.from_config(plant, size=1),      # JIT warm-up
                         batch.ControllerBatch.from_config(cfg, size=1), 0.01)
    steps = plant.steps_for_periods(opts.periods)
    return {'case': f'config/paper.yaml in each mode, {opts.periods:g} forcing periods '
                    f'({steps} RK4 steps per scenario)',
            'periods': opts.periods, 'steps_per_run': steps, 'repeat': opts.repeat,
            'laws': [measure(name, opts) for name in registry.names()]}


def table(r: dict) -> str:
    """Return one row per law: ns per scenario-step of the kernel, of the fallback, ratio."""
    lines = [f"case: {r['case']}; best of {r['repeat']}",
             '| law | kernel: scenarios, ns per scenario-step | fallback: scenarios, ns per '
             'scenario-step | fallback / kernel |', '|---|---|---|---|']
    for law in r['laws']:
        k, f = law['kernel'], law['fallback']
        lines.append(f"| {law['law']} | "
                     + (f"{k['scenarios']}, {k['ns_per_scenario_step']:.3g}" if k else
                        'no kernel branch')
                     + f" | {f['scenarios']}, {f['ns_per_scenario_step']:.4g} | "
                     f"{fmt(law['fallback_over_kernel'], '.0f')}"
                     + (' x |' if k else ' |'))
    lines.append('fallback: the scalar core scenario by scenario (closed_loop.simulate through '
                 "the law's step), what the batch engine runs for a law without a kernel "
                 'branch; for a built-in law forced by calling batch.scalar_reference per '
                 'scenario')
    return '\n'.join(lines)
