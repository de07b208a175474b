"""The bench: its sections in order, its options, and the run that writes bench/results.json.

Each section is a module with ``KEY``, ``TITLE``, an ``Options`` dataclass, ``run(options) ->
dict`` (JSON-able) and ``table(result) -> str``. :func:`run_bench` runs the sections asked
for, prints each table, and merges each result under its key into the results file (the
results of sections not run are kept), next to the machine state (load average, CPU count
and model, Python/numpy/scipy versions). The ROS sections start their processes with
localhost-only discovery (ROS_AUTOMATIC_DISCOVERY_RANGE, as scripts/env.sh sets it) in
ROS_DOMAIN_ID.
"""

from dataclasses import dataclass, replace
import os
from types import ModuleType
from typing import Callable, Dict, Tuple

from truss_bench import ceiling, core, laws, lockstep, middleware, realtime, soak, sweep
from truss_bench.common import ROOT
from truss_bench.machine import describe, machine_state, write_results


@dataclass(frozen=True)
class BenchOptions:
    """The options of a bench run (``scripts/bench --help``); each section takes its part."""

    sections: Tuple[str, ...] = ('middleware', 'lockstep', 'realtime', 'core', 'sweep', 'soak',
                                 'laws', 'ceiling')
    periods: float = 40.0                   # forcing periods per run (the paper case)
    round_trips: int = 2000                 # middleware: round trips per executor pair
    messages: int = 20000                   # middleware: messages per throughput run
    duration: float = 10.0                  # realtime: seconds measured
    soak_states: int = 1_000_000            # soak: plant steps of the run
    sizes: Tuple[int, ...] = (1, 10, 100, 1000, 10000, 100000)   # core: scenarios per call
    repeat: int = 3                         # core: best of
    sweep_scenarios: int = 10000            # sweep: paper-case runs per engine
    law_scenarios: int = 1000               # laws: scenarios per kernel call
    methods: Tuple[str, ...] = ('RK45', 'DOP853')     # core: solve_ivp methods
    ceiling_rates: Tuple[float, ...] = ceiling.Options.rates   # ceiling: state rates, Hz
    ceiling_duration: float = ceiling.Options.duration         # ceiling: seconds per run
    hogs: int = ceiling.Options.hogs        # ceiling: CPU hogs beside the loaded runs
    out: str = os.path.join(ROOT, 'bench', 'results.json')

    def quick(self) -> 'BenchOptions':
        """Return the options of a smoke run: everything small, once."""
        return replace(self, periods=2.0, repeat=1,
                       sizes=tuple(m for m in self.sizes if m <= 100) or (1,),
                       round_trips=min(self.round_trips, 300),
                       messages=min(self.messages, 3000), duration=min(self.duration, 3.0),
                       soak_states=min(self.soak_states, 20000),
                       sweep_scenarios=min(self.sweep_scenarios, 200),
                       law_scenarios=min(self.law_scenarios, 100),
                       ceiling_rates=self.ceiling_rates[1:2] or self.ceiling_rates,
                       ceiling_duration=min(self.ceiling_duration, 1.0), hogs=0)


@dataclass(frozen=True)
class Section:
    """One section: its module and the options it takes from the run's (and earlier results)."""

    module: ModuleType
    options: Callable[[BenchOptions, Dict[str, dict]], object]

    @property
    def key(self) -> str:
        return self.module.KEY

    @property
    def title(self) -> str:
        return self.module.TITLE


SECTIONS = (   # in the order they run: lockstep takes section 1's floor from this run
    Section(middleware, lambda o, done: middleware.Options(o.round_trips, o.messages)),
    Section(lockstep, lambda o, done: lockstep.Options(
        o.periods, lockstep.find_floor(done.get(middleware.KEY), o.out))),
    Section(realtime, lambda o, done: realtime.Options(o.duration)),
    Section(core, lambda o, done: core.Options(o.periods, o.sizes, o.repeat, o.methods)),
    Section(sweep, lambda o, done: sweep.Options(o.sweep_scenarios, o.periods)),
    Section(soak, lambda o, done: soak.Options(o.soak_states)),
    Section(laws, lambda o, done: laws.Options(o.periods, o.law_scenarios, repeat=o.repeat)),
    Section(ceiling, lambda o, done: ceiling.Options(o.ceiling_rates, o.ceiling_duration,
                                                     o.hogs)),
)
KEYS = tuple(s.key for s in SECTIONS)


def run_bench(options: BenchOptions, say: Callable[[str], None] = print) -> Dict[str, dict]:
    """Run the sections of ``options``, print their tables, and write the results file.

    Returns the result of each section run, by key (as written to ``options.out``).
    """
    machine = machine_state()
    say(describe(machine))
    results: Dict[str, dict] = {}
    for section in SECTIONS:
        if section.key not in options.sections:
            continue
        say(f'\n## {section.title}')
        start = {'timestamp': machine_state()['timestamp'],
                 'load_average_before': list(os.getloadavg())}
        result = section.module.run(section.options(options, results))
        results[section.key] = {**result, **start, 'load_average_after': list(os.getloadavg())}
        say(section.module.table(results[section.key]))
    write_results(options.out, machine, results)
    say(f'\nwrote {options.out}')
    return results
