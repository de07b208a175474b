"""Section 5, soak: 10^6 state messages through controller and recorder, and their memory.

``states`` (10^6) state messages of the lockstep paper case through plant, controller and
recorder, with each process's resident memory sampled every second: at 5 % of the run (after
start-up, by the plant's progress in its status file), at the end, its growth.
"""

from dataclasses import dataclass
import os
import tempfile
import time

from truss_bench.common import PAPER_YAML, fmt, paper_case, ros_environment
from truss_bench.probes import rss_mib
from truss_plant.core.model import decimation
from truss_runtime.processes import NodeProcess, stop_run
from truss_runtime.status import read_status

KEY = 'soak'
TITLE = '5. Soak: 10^6 states through controller and recorder, memory'
SAMPLE_PERIOD = 1.0         # s between two samples of the memory
TIMEOUT = 7200.0            # s the run may take


@dataclass(frozen=True)
class Options:
    """The length of the soak run: plant steps (= state messages)."""

    states: int = 1_000_000


def _done(plant_status: str) -> float:
    """Return the fraction of the run the plant has done (its status file's ``progress``)."""
    progress = read_status(plant_status).get('progress') or {}
    return progress['tau'] / progress['tau_end'] if progress.get('tau_end') else 0.0


def run(opts: Options) -> dict:
    """Run the lockstep paper case over ``states`` plant steps; sample every process's RSS."""
    from truss_bringup.experiment import describe, prepare
    from truss_studies.run_log import read_run
    ros_environment()
    plant, cfg = paper_case('fuzzy')
    periods = opts.states / (2.0 * plant.plant_rate_factor)
    steps = plant.steps_for_periods(periods)
    n_dec = decimation(plant.plant_rate_factor, cfg.control_rate_factor)
    result = {'case': f'config/paper.yaml, mode fuzzy, lockstep, {periods:g} forcing periods '
                      f'({steps} states, {steps // n_dec} commands), with the recorder',
              'states_expected': steps, 'commands_expected': steps // n_dec}
    with tempfile.TemporaryDirectory(prefix='bench_soak_') as out:
        experiment = describe(out, PAPER_YAML, (), 'lockstep', periods)   # as run_experiment
        prepare(experiment)
        mcap_path = experiment.recording
        procs = [NodeProcess(p.name, p.package, p.executable, p.ros_arguments(),
                             os.path.join(out, f'{p.name}.log')) for p in experiment.processes]
        recorder, controller, plant_proc = procs
        plant_status = experiment.process(plant_proc.name).status_file
        samples = {p.name: [] for p in procs}         # (fraction of the run done, MiB)
        t0 = time.perf_counter()
        for p in procs:
            p.start()
        try:
            while plant_proc.poll() is None and time.perf_counter() - t0 < TIMEOUT:
                time.sleep(SAMPLE_PERIOD)
                done = _done(plant_status)
                for p in procs:
                    mib = rss_mib(p.process.pid) if p.poll() is None else None
                    if mib is not None:
                        samples[p.name].append((done, mib))
            result['wall_seconds'] = time.perf_counter() - t0
        finally:
            result['exit_codes'] = stop_run(plant_proc, controller, recorder, lockstep=True)
        log = read_run(mcap_path)
    result['states_recorded'], result['commands_recorded'] = log.steps_recorded()
    result['memory'] = {}
    for name, rows in samples.items():
        warm = [mib for done, mib in rows if done >= 0.05] or [mib for _, mib in rows]
        start, end = (warm[0], warm[-1]) if warm else (None, None)
        growth = None if start is None else end - start
        result['memory'][name] = {
            'start_mib': start, 'end_mib': end, 'growth_mib': growth,
            'growth_per_1e5_states_mib': None if growth is None else growth * 1e5 / steps,
            'max_mib': max((m for _, m in rows), default=None), 'samples': len(rows)}
    return result


def table(r: dict) -> str:
    """Return the memory of each process at the start and end of the run, and the counts."""
    lines = [f"case: {r['case']}",
             '| process | RSS at 5 % (MiB) | RSS at the end (MiB) | growth (MiB) | '
             'growth per 10^5 states (MiB) | max (MiB) |', '|---|---|---|---|---|---|']
    for name, m in r['memory'].items():
        lines.append(f"| {name} | {fmt(m['start_mib'], '.1f')} | {fmt(m['end_mib'], '.1f')} "
                     f"| {fmt(m['growth_mib'], '+.1f')} | "
                     f"{fmt(m['growth_per_1e5_states_mib'], '+.2f')} | "
                     f"{fmt(m['max_mib'], '.1f')} |")
    lines += [f"states recorded: {r['states_recorded']} of {r['states_expected']}, commands "
              f"{r['commands_recorded']} of {r['commands_expected']}; wall "
              f"{r['wall_seconds']:.0f} s ({r['states_expected'] / r['wall_seconds']:.0f} "
              f"states/s); exit codes {r['exit_codes']}",
              'Limits: RSS includes the interpreter, rclpy and Fast DDS (tens of MiB at start); '
              "the recorder's MCAP chunk buffer is bounded by its chunk size and flush period."]
    return '\n'.join(lines)
