"""Read a recorded run (MCAP, rosbag2 flavour) back into arrays for analysis and checks.

A recording may hold several plant-controller pairs, each in a namespace of its own
(``--ros-args -r __ns:=/rig_a`` moves a pair's topics to ``/rig_a/truss/...``): ``read_run``
reads one of them, the default namespace (``/truss/...``) unless told otherwise.
"""

from dataclasses import dataclass, field
from typing import Dict, List, NamedTuple, Optional

import numpy as np

from fuzzy_fl_controller.core.closed_loop import Trajectory
from truss_recording.parts import open_mcap

STATE_FIELDS = ('step', 'tau', 'x', 'x_dot', 'force')
TRUSS_TOPICS = ('truss/state', 'truss/force_command', 'truss/controller_status')  # relative
DEFAULT_NAMESPACE = '/'


class NamespaceNotFound(ValueError):
    """The recording has no truss topics in the namespace asked for.

    The message lists the namespaces it has.
    """


def normalize_namespace(namespace: str) -> str:
    """Return ``namespace`` absolute, without a trailing '/'.

    ``'rig_a'``, ``'/rig_a/'`` -> ``'/rig_a'``; ``''`` and ``'/'`` -> ``'/'``.
    """
    parts = [p for p in namespace.split('/') if p]
    return '/' + '/'.join(parts)


def namespaced_topics(namespace: str) -> List[str]:
    """Return the state, command and status topics of the pair in ``namespace``."""
    ns = normalize_namespace(namespace).rstrip('/')
    return [f'{ns}/{t}' for t in TRUSS_TOPICS]


def recorded_namespaces(topics) -> List[str]:
    """Return the namespaces of the truss pairs among ``topics``, sorted.

    A topic ``<ns>/truss/state``, ``.../force_command`` or ``.../controller_status`` names
    the pair ``<ns>``.
    """
    found = set()
    for topic in topics:
        for relative in TRUSS_TOPICS:
            if topic == '/' + relative or topic.endswith('/' + relative):
                found.add(normalize_namespace(topic[:-len(relative)]))
    return sorted(found)


class StepCounts(NamedTuple):
    """Plant steps (states) and control steps (commands) in a log, each counted once."""

    states: int
    commands: int


@dataclass
class RunLog:
    """The truss topics of one recorded run, one array per field, in recorded order."""

    path: str
    states: Dict[str, np.ndarray]
    commands: Dict[str, np.ndarray]
    status: Dict[str, np.ndarray]
    metadata: Dict[str, Dict[str, str]]
    counts: Dict[str, int] = field(default_factory=dict)
    truncated: bool = False
    warning: Optional[str] = None     # what an unfinished file lacks (None when finished)
    namespace: str = DEFAULT_NAMESPACE   # of the pair read

    def steps_recorded(self) -> StepCounts:
        """Count the plant steps and control steps the log holds.

        The distinct ``step`` values of the states and of the commands. A lockstep plant
        re-sends its first request until the controller answers, and a repeated request is
        answered again with the same command: each copy is in the log and counts once.
        """
        return StepCounts(int(len(np.unique(self.states['step']))),
                          int(len(np.unique(self.commands['step']))))

    def trajectory(self) -> Trajectory:
        """Return the state samples in step order, one per plant step.

        As scripts/simulate writes them. A lockstep plant re-sends its first request until
        the controller answers: the same sample again, recorded each time; the first is kept.
        ``disturbance_estimate`` is NaN (not in the states).
        """
        order = np.argsort(self.states['step'], kind='stable')
        _, first = np.unique(self.states['step'][order], return_index=True)
        order = order[first]
        s = {k: v[order] for k, v in self.states.items()}
        return Trajectory(s['tau'], s['x'], s['x_dot'], s['force'],
                          np.full(len(order), np.nan))


def read_run(path: str, namespace: Optional[str] = None) -> RunLog:
    """Decode the state, command and status messages and the metadata of a run file.

    Reads files whose recorder was killed too (:class:`~truss_recording.reader.McapFile`):
    every complete record counts, ``RunLog.truncated`` and ``RunLog.warning`` tell. A
    recording split into several files is read as one
    (:func:`~truss_recording.parts.open_mcap`).

    Parameters
    ----------
    path : str
        The MCAP file (the first, for a recording split into several).
    namespace : str, optional
        The pair to read (``<ns>/truss/...``); None: the default namespace, ``/truss/...``.

    Returns
    -------
    RunLog
        The pair's topics, one array per field, in recorded order.

    Raises
    ------
    McapReadError
        A ValueError, for a file that is missing or not MCAP.
    NamespaceNotFound
        A ValueError listing the namespaces recorded, when the file has no truss topic in
        ``namespace`` but has some elsewhere, or ``namespace`` is not the default.
    """
    ns = normalize_namespace(namespace or DEFAULT_NAMESPACE)
    mcap_file = open_mcap(path)
    state_topic, command_topic, status_topic = namespaced_topics(ns)
    found = recorded_namespaces(c.topic for c in mcap_file.channels.values())
    if ns not in found and (found or ns != DEFAULT_NAMESPACE):
        recorded = (', '.join(f"'{n}'" for n in found) if found
                    else 'none (no truss topic recorded)')
        raise NamespaceNotFound(f"{path}: no truss topics in namespace '{ns}' (no "
                                f'{state_topic}); namespaces recorded: {recorded}')
    rows: Dict[str, List] = {state_topic: [], command_topic: [], status_topic: []}
    counts: Dict[str, int] = {}
    for channel, message, msg in mcap_file.decoded_messages(list(rows)):
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if channel.topic == state_topic:
            rows[channel.topic].append((msg.step, msg.tau, msg.x, msg.x_dot, msg.force,
                                        message.log_time, message.publish_time))
        elif channel.topic == command_topic:
            rows[channel.topic].append((msg.step, msg.force, message.log_time,
                                        message.publish_time))
        else:
            rows[channel.topic].append((msg.step, msg.error, msg.s, msg.disturbance_estimate,
                                        msg.force, float(msg.saturated), msg.mode))
    states = _columns(rows[state_topic], STATE_FIELDS + ('log_time', 'publish_time'))
    commands = _columns(rows[command_topic], ('step', 'force', 'log_time', 'publish_time'))
    status = _columns(rows[status_topic],
                      ('step', 'error', 's', 'disturbance_estimate', 'force', 'saturated',
                       'mode'))
    return RunLog(path, states, commands, status, dict(mcap_file.metadata), counts,
                  not mcap_file.complete, mcap_file.unfinished_warning(), ns)


def _columns(rows: List[tuple], names) -> Dict[str, np.ndarray]:
    if not rows:
        return {n: np.array([]) for n in names}
    cols = list(zip(*rows))
    return {n: np.array(c) for n, c in zip(names, cols)}
