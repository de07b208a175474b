"""Read a recorded run (MCAP, rosbag2 flavour) back into arrays for analysis and checks."""

from dataclasses import dataclass, field
from typing import Dict, List, NamedTuple, Optional

import numpy as np

from fuzzy_fl_controller.closed_loop import Trajectory
from fuzzy_fl_controller.mcap_reader import McapFile

STATE_FIELDS = ('step', 'tau', 'x', 'x_dot', 'force')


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

    def steps_recorded(self) -> StepCounts:
        """How many plant steps and control steps the log holds: distinct ``step`` values
        of the states and of the commands. A lockstep plant re-sends its first request until
        the controller answers, and a repeated request is answered again with the same
        command: each copy is in the log and counts once."""
        return StepCounts(int(len(np.unique(self.states['step']))),
                          int(len(np.unique(self.commands['step']))))

    def trajectory(self) -> Trajectory:
        """The state samples in step order, one per plant step, as scripts/simulate writes
        them (a lockstep plant re-sends its first request until the controller answers: the
        same sample again, recorded each time; the first is kept)."""
        order = np.argsort(self.states['step'], kind='stable')
        _, first = np.unique(self.states['step'][order], return_index=True)
        order = order[first]
        s = {k: v[order] for k, v in self.states.items()}
        return Trajectory(s['tau'], s['x'], s['x_dot'], s['force'],
                          np.full(len(order), np.nan))


def read_run(path: str) -> RunLog:
    """Decode the state, command and status messages and the metadata of a run file.

    Reads files whose recorder was killed too (:class:`~fuzzy_fl_controller.mcap_reader.
    McapFile`): every complete record counts, ``RunLog.truncated`` and ``RunLog.warning``
    tell. McapReadError (a ValueError) for a file that is missing or not MCAP.
    """
    mcap_file = McapFile(path)
    rows: Dict[str, List] = {'/truss/state': [], '/truss/force_command': [],
                             '/truss/controller_status': []}
    counts: Dict[str, int] = {}
    for channel, message, msg in mcap_file.decoded_messages(list(rows)):
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if channel.topic == '/truss/state':
            rows[channel.topic].append((msg.step, msg.tau, msg.x, msg.x_dot, msg.force,
                                        message.log_time, message.publish_time))
        elif channel.topic == '/truss/force_command':
            rows[channel.topic].append((msg.step, msg.force, message.log_time))
        else:
            rows[channel.topic].append((msg.step, msg.error, msg.s, msg.disturbance_estimate,
                                        msg.force, float(msg.saturated), msg.mode))
    states = _columns(rows['/truss/state'], STATE_FIELDS + ('log_time', 'publish_time'))
    commands = _columns(rows['/truss/force_command'], ('step', 'force', 'log_time'))
    status = _columns(rows['/truss/controller_status'],
                      ('step', 'error', 's', 'disturbance_estimate', 'force', 'saturated',
                       'mode'))
    return RunLog(path, states, commands, status, dict(mcap_file.metadata), counts,
                  not mcap_file.complete, mcap_file.unfinished_warning())


def _columns(rows: List[tuple], names) -> Dict[str, np.ndarray]:
    if not rows:
        return {n: np.array([]) for n in names}
    cols = list(zip(*rows))
    return {n: np.array(c) for n, c in zip(names, cols)}
