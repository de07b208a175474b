"""Section 8, the realtime ceiling: the highest state rate the closed loop holds.

For each state rate (``seconds_per_tau`` scaled: 0.159155 s per tau is 1 kHz; the controller
at one fifth), ``run_experiment --mode realtime`` with the recorder runs for ``duration``
seconds (the first :data:`WARMUP` seconds left out), quiet and beside ``hogs`` CPU hogs
(``python3 -c 'while True: pass'`` at default priority). Every figure comes from the
recording, by the writers' publish stamps and, beside them, by the recorder's receive times,
but CPU per node, which comes from /proc, sampled while the run goes (with whether any thread
of the node ran SCHED_FIFO: ``thread_priority`` granted). A rate is held when at most
:data:`LATE_LIMIT` of the state periods are late (over 1.5 x nominal), the p99 period error
(|interval - nominal|) is at most :data:`P99_LIMIT` of the period, both by the publish
stamps, the achieved rate is within :data:`RATE_TOLERANCE` of nominal and no state is lost;
the ceiling is the highest rate measured that is held.
"""

from dataclasses import dataclass
import os
import subprocess
import sys
import tempfile
import time
from typing import Dict, Optional, Tuple

import numpy as np

from truss_bench.common import PAPER_YAML, fmt, percentiles_us, ros_environment
from truss_runtime.status import read_status

KEY = 'ceiling'
TITLE = '8. The realtime ceiling: the highest state rate held'
SECONDS_PER_TAU_1KHZ = 0.159155     # s per tau at 1 kHz state rate (plant step h = pi/500)
LATE_LIMIT = 0.001                  # at most 0.1 % of periods over 1.5 x nominal
P99_LIMIT = 0.25                    # p99 |interval - nominal| at most 25 % of the period
RATE_TOLERANCE = 0.01               # the achieved rate within 1 % of nominal
NODES = ('truss_plant', 'fuzzy_fl_controller', 'mcap_recorder')
STEPS_PER_PERIOD = 2000             # plant steps per forcing period (plant_rate_factor 1000)
WARMUP = 0.5                        # s of each run's start left out of its figures
RUN_MARGIN = 120.0                  # s a run may take beyond its duration (start, stop)


@dataclass(frozen=True)
class Options:
    """What section 8 measures: state rates (Hz), seconds per run, hogs beside."""

    rates: Tuple[float, ...] = (159.155, 1000.0, 2000.0, 4000.0, 8000.0)
    duration: float = 5.0
    hogs: int = 2


def period_figures(stamps_ns: np.ndarray, steps: np.ndarray, nominal_s: float) -> dict:
    """Return the figures of one topic's stream: rate, late share, period error, losses.

    Parameters
    ----------
    stamps_ns : ndarray
        Times of the messages in ns (publish stamps or receive times), ascending.
    steps : ndarray or None
        Their step indices, in the same order (a gap is a message lost or never sent).
    nominal_s : float
        The nominal period, s.

    Returns
    -------
    dict
        ``count``, ``rate_hz`` (achieved), ``late_share`` (intervals over 1.5 nominal),
        ``p50_us``/``p99_us``/``max_us`` of |interval - nominal| and ``lost``: the steps
        missing between the first and the last (states: every step is published), or None
        for ``steps`` None.
    """
    if len(stamps_ns) < 2:
        return {'count': int(len(stamps_ns)), 'rate_hz': None, 'late_share': None,
                'p50_us': None, 'p99_us': None, 'max_us': None, 'lost': None}
    intervals = np.diff(stamps_ns.astype(np.int64)) * 1e-9
    error = percentiles_us(np.abs(intervals - nominal_s) * 1e9)
    lost = None if steps is None else int(steps[-1] - steps[0]) + 1 - len(stamps_ns)
    return {'count': int(len(stamps_ns)),
            'rate_hz': (len(stamps_ns) - 1) / max(intervals.sum(), 1e-12),
            'late_share': float(np.mean(intervals > 1.5 * nominal_s)),
            'p50_us': error['p50_us'], 'p99_us': error['p99_us'], 'max_us': error['max_us'],
            'lost': lost}


def held(state: dict, nominal_s: float) -> bool:
    """Return whether a rate is held by the rule of this section (publish stamps).

    At most LATE_LIMIT late and the p99 period error at most P99_LIMIT of the period, the
    achieved rate within RATE_TOLERANCE of nominal and no state lost.
    """
    return (state['late_share'] is not None and state['late_share'] <= LATE_LIMIT
            and state['p99_us'] <= P99_LIMIT * nominal_s * 1e6
            and abs(state['rate_hz'] * nominal_s - 1.0) <= RATE_TOLERANCE
            and state['lost'] == 0)


class CpuSampler:
    """CPU seconds of processes from /proc/PID/stat, and whether a thread runs SCHED_FIFO."""

    def __init__(self):
        self.cpu: Dict[str, float] = {}
        self.fifo: Dict[str, bool] = {}
        self.tick = os.sysconf('SC_CLK_TCK')

    def sample(self, name: str, pid: int) -> None:
        """Read the process's utime + stime and its threads' scheduling policies now."""
        try:
            with open(f'/proc/{pid}/stat', encoding='ascii') as f:
                fields = f.read().rsplit(')', 1)[1].split()
            self.cpu[name] = (int(fields[11]) + int(fields[12])) / self.tick
            fifo = self.fifo.get(name, False)
            for tid in os.listdir(f'/proc/{pid}/task'):
                with open(f'/proc/{pid}/task/{tid}/stat', encoding='ascii') as f:
                    fifo = fifo or f.read().rsplit(')', 1)[1].split()[38] == '1'
            self.fifo[name] = fifo
        except (OSError, IndexError, ValueError):
            pass                        # the process has ended: its last sample stands


def _run(out: str, rate: float, duration: float) -> dict:
    """Run the loop at ``rate`` Hz for ``duration`` s with the recorder; its figures."""
    from truss_studies.run_log import read_run
    seconds_per_tau = SECONDS_PER_TAU_1KHZ * 1000.0 / rate
    periods = max(duration * rate / STEPS_PER_PERIOD, 0.05)
    cmd = [sys.executable, '-m', 'truss_bringup.tools.run_experiment', '--out', out,
           '--params', PAPER_YAML, '--mode', 'realtime', '--periods', repr(periods),
           '--set', f'/**.seconds_per_tau={seconds_per_tau!r}', '--no-progress',
           '--timeout', repr(duration + RUN_MARGIN)]
    sampler = CpuSampler()
    started = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)
    while proc.poll() is None:
        for name in NODES:
            pid = read_status(os.path.join(out, f'{name}.status.json')).get('pid')
            if pid:
                sampler.sample(name, pid)
        time.sleep(0.2)
    _, err = proc.communicate()
    wall = time.monotonic() - started
    result = {'rate_hz': rate, 'seconds_per_tau': seconds_per_tau, 'periods': periods,
              'exit_code': proc.returncode, 'wall_seconds': wall,
              'cpu_seconds': sampler.cpu, 'sched_fifo': sampler.fifo}
    if proc.returncode != 0:
        result['error'] = err.strip().splitlines()[-1:] or ['(no output)']
        return result
    run = read_run(os.path.join(out, 'run.mcap'))
    start = int(np.min(run.states['publish_time'])) + int(WARMUP * 1e9)
    for key, table, nominal in (('state', run.states, 1.0 / rate),
                                ('command', run.commands, 5.0 / rate)):
        order = np.argsort(table['publish_time'], kind='stable')
        publish = np.asarray(table['publish_time'])[order]
        kept = publish >= start
        # every state step is published (lost: steps missing); a realtime controller takes
        # the newest state, so its commands' steps need not be consecutive multiples
        steps = np.asarray(table['step'])[order][kept] if key == 'state' else None
        result[key] = {
            'publish': period_figures(publish[kept], steps, nominal),
            'receive': period_figures(np.sort(np.asarray(table['log_time'])[order][kept]),
                                      steps, nominal)}
    result['held'] = held(result['state']['publish'], 1.0 / rate)
    return result


def _hogs(count: int) -> list:
    """Start ``count`` CPU hogs at default priority; the Popen objects."""
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass'],
                             stdin=subprocess.DEVNULL) for _ in range(count)]


def run(opts: Options) -> dict:
    """Measure every rate quiet and beside the hogs; the ceiling of each condition."""
    ros_environment()
    result = {'rule': f'held: at most {LATE_LIMIT:.1%} of state periods over 1.5 x nominal, '
                      f'p99 |interval - nominal| <= {P99_LIMIT:.0%} of the period, the rate '
                      f'within {RATE_TOLERANCE:.0%} of nominal and no state lost, by the '
                      'publish stamps of the recording',
              'duration': opts.duration, 'conditions': {}}
    for condition, hogs in (('quiet', 0), (f'beside {opts.hogs} CPU hogs', opts.hogs)):
        if condition != 'quiet' and hogs <= 0:
            continue
        runs = []
        hog_procs = _hogs(hogs)
        try:
            for rate in opts.rates:
                with tempfile.TemporaryDirectory(prefix='bench_ceiling_') as out:
                    runs.append(_run(out, rate, opts.duration))
        finally:
            for p in hog_procs:
                p.kill()
                p.wait()
        ceiling: Optional[float] = max((r['rate_hz'] for r in runs if r.get('held')),
                                       default=None)
        result['conditions'][condition] = {'runs': runs, 'ceiling_hz': ceiling}
    return result


def table(r: dict) -> str:
    """Return one row per condition and rate: the figures of the recording, CPU per node."""
    lines = [f"rule: {r['rule']}; {r['duration']:g} s per run with the recorder",
             '| condition | state Hz | achieved Hz | late % | period error p50 / p99 / max us '
             '(publish) | p99 us (receive) | commands: late % / p99 us | states lost | '
             'CPU % plant / controller / recorder | SCHED_FIFO | held |',
             '|---|---|---|---|---|---|---|---|---|---|---|']
    for condition, c in r['conditions'].items():
        for x in c['runs']:
            wall = max(x['wall_seconds'], 1e-9)
            cpu = ' / '.join(fmt(100 * x['cpu_seconds'][n] / wall) if n in x['cpu_seconds']
                             else '-' for n in NODES)
            fifo = ', '.join(n for n in NODES if x['sched_fifo'].get(n)) or 'none'
            if 'error' in x:
                lines.append(f"| {condition} | {x['rate_hz']:g} | run failed: "
                             f"{x['error'][0]} | | | | | | {cpu} | {fifo} | no |")
                continue
            s, sr, cm = x['state']['publish'], x['state']['receive'], x['command']['publish']
            lines.append(
                f"| {condition} | {x['rate_hz']:g} | {s['rate_hz']:.1f} | "
                f"{100 * s['late_share']:.2f} | {fmt(s['p50_us'])} / {fmt(s['p99_us'])} / "
                f"{fmt(s['max_us'])} | {fmt(sr['p99_us'])} | {100 * cm['late_share']:.2f} / "
                f"{fmt(cm['p99_us'])} | {s['lost']} | {cpu} | {fifo} | "
                f"{'yes' if x['held'] else 'no'} |")
        lines.append(f"ceiling {condition}: "
                     + (f"{c['ceiling_hz']:g} Hz" if c['ceiling_hz'] else 'no rate held'))
    lines.append('CPU % is of one core over the run, start-up included (from /proc); '
                 'SCHED_FIFO names the nodes with a thread that ran it (thread_priority '
                 'granted).')
    return '\n'.join(lines)
