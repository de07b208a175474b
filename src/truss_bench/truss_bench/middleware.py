"""Section 1, middleware: round trip and no-loss throughput between two processes.

Round trip with the project's messages (TrussState with command_requested from A, the
ForceCommand of that step back from an echo process B), median and p99 over
``round_trips``, for rclpy's SingleThreadedExecutor and EventsExecutor on either side;
no-loss throughput (reliable KEEP_ALL, received == sent) per receiving executor.
"""

from dataclasses import dataclass
import tempfile

from truss_bench import probes
from truss_bench.common import NODE_EXECUTOR, fmt, percentiles_us, ros_environment
from truss_bench.role_processes import start_echo, stop_role

KEY = 'middleware'
TITLE = '1. Middleware: round trip and throughput between two processes'


@dataclass(frozen=True)
class Options:
    """What section 1 measures: round trips per executor pair, messages per throughput run."""

    round_trips: int = 2000
    messages: int = 20000
    warmup: int = 50            # round trips per pair before those counted


def run(opts: Options) -> dict:
    """Measure round trips (both executors on either side) and no-loss throughput."""
    ros_environment()
    executors = list(probes.EXECUTORS)
    result = {'round_trips': opts.round_trips, 'warmup': opts.warmup,
              'throughput_messages': opts.messages, 'pairs': [], 'throughput': [],
              'echo_processes': []}
    with tempfile.TemporaryDirectory(prefix='bench_middleware_') as logs:
        for echo_executor in executors:
            with start_echo(echo_executor, logs) as echo:
                for ping_executor in executors:
                    try:
                        ns = probes.measure_round_trips(ping_executor, opts.round_trips,
                                                        warmup=opts.warmup)
                        pair = {'ping': ping_executor, 'echo': echo_executor,
                                **percentiles_us(ns)}
                    except RuntimeError as exc:
                        pair = {'ping': ping_executor, 'echo': echo_executor,
                                **percentiles_us([]), 'error': str(exc)}
                    result['pairs'].append(pair)
                result['throughput'].append({'executor': echo_executor,
                                             **probes.measure_throughput(opts.messages)})
                result['echo_processes'].append(stop_role(echo, executor=echo_executor))
    medians = {p['ping']: p['p50_us'] for p in result['pairs'] if p['ping'] == p['echo']}
    result['floor_executor'] = NODE_EXECUTOR
    result['floor_median_us'] = medians[NODE_EXECUTOR]
    result['single_threaded_median_us'] = medians['SingleThreadedExecutor']
    return result


def table(r: dict) -> str:
    """Return round trips per executor pair, then no-loss throughput per receiving executor."""
    lines = [f"{r['round_trips']} round trips per pair (after {r['warmup']} not counted): "
             'TrussState(command_requested=True) from process A, ForceCommand of the same '
             'step back from echo process B, one message in flight; QoS LOOP_QOS',
             '| pinging side (A) | echo side (B) | median us | p99 us | min us | max us |',
             '|---|---|---|---|---|---|']
    for pair in r['pairs']:
        lines.append(f"| {pair['ping']} | {pair['echo']} | {fmt(pair['p50_us'])} | "
                     f"{fmt(pair['p99_us'])} | {fmt(pair['min_us'])} | "
                     f"{fmt(pair['max_us'])} |")
    lines += ['', f"throughput: {r['throughput_messages']} TrussState from A (published as "
              'fast as a reliable KEEP_ALL writer takes them) to B, counted by B',
              '| receiving executor (B) | sent | received | lost | messages/s | '
              's in publish() |', '|---|---|---|---|---|---|']
    for t in r['throughput']:
        lines.append(f"| {t['executor']} | {t['sent']} | {fmt(t['received'], 'd')} | "
                     f"{fmt(t['lost'], 'd')} | {fmt(t.get('messages_per_second'))} | "
                     f"{fmt(t.get('publish_seconds'), '.2f')} |")
    lines.append(
        f"floor (A and B {r['floor_executor']}, as the project's nodes): median "
        f"{r['floor_median_us']:.0f} us (both SingleThreadedExecutor: "
        f"{fmt(r.get('single_threaded_median_us'))} us). Limits: per message the callback "
        "and the message conversion in Python on both sides, and for the SingleThreadedExecutor "
        'its wait set, rebuilt in Python for every spin_once; far above the DDS transport. '
        "Throughput is bound by the receiver's callback rate; the publisher blocks when the "
        'writer history is full (backpressure, no loss by design). Two cores shared with the '
        'other load.')
    return '\n'.join(lines)
