"""What ``ros2 bag info`` prints about a recording, plus this project's run metadata.

Works on unfinished files too (read through :class:`~truss_recording.reader.McapFile`),
and says so; a recording split into several files is described as one, its files listed
(:func:`truss_recording.parts.open_mcap`), as ``ros2 bag info`` lists a split bag's.
"""

import datetime
import os
from typing import Dict, List

from truss_recording.parts import open_mcap
from truss_recording.reader import McapFile

LABEL_WIDTH = 19      # ros2 bag info aligns its values after 'Topic information: '


def human_size(size: int) -> str:
    """Bytes as rosbag2 prints them (B, KiB, MiB, GiB with one decimal)."""
    value = float(size)
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if value < 1024 or unit == 'GiB':
            return f'{value:.0f} {unit}' if unit == 'B' else f'{value:.1f} {unit}'
        value /= 1024
    return f'{value:.1f} TiB'


def _time(ns: int) -> str:
    """As ros2 bag info: 'Dec 15 2026 00:22:59.123456789 (1797294179.123456789)' (local)."""
    sec, nsec = divmod(ns, 1_000_000_000)
    local = datetime.datetime.fromtimestamp(sec)
    return f"{local.strftime('%b %d %Y %H:%M:%S')}.{nsec:09d} ({sec}.{nsec:09d})"


def _line(label: str, value: str) -> str:
    return (f'{label + ":" if label else "":<{LABEL_WIDTH}}{value}').rstrip()


def topic_rows(mcap_file: McapFile) -> List[Dict]:
    """Per topic: name, type, count, serialization format, rate (messages per second)."""
    c = mcap_file.contents
    first_ns, last_ns = mcap_file.channel_time_ranges()
    rows = []
    for cid, channel in sorted(c.channels.items(), key=lambda item: item[1].topic):
        schema = c.schemas.get(channel.schema_id)
        count = c.counts.get(cid, 0)
        span = (last_ns.get(cid, 0) - first_ns.get(cid, 0)) / 1e9
        rows.append({'topic': channel.topic, 'type': schema.name if schema else '',
                     'count': count, 'serialization_format': channel.message_encoding,
                     'rate_hz': (count - 1) / span if count > 1 and span > 0 else 0.0})
    return rows


def describe(path: str) -> str:
    """Return the info text of the recording at ``path`` (McapReadError if it is not MCAP)."""
    mcap_file = open_mcap(path)
    c = mcap_file.contents
    profile = c.header.profile if c.header else ''
    files = [os.path.basename(p) for p in getattr(mcap_file, 'paths', [path])]
    lines = ['', *(_line('Files' if i == 0 else '', name) for i, name in enumerate(files)),
             _line('Bag size', human_size(c.size)),
             _line('Storage id', 'mcap' + (f' (profile {profile})' if profile != 'ros2'
                                           else '')),
             _line('ROS Distro', _ros_distro(mcap_file)),
             _line('Duration', f'{(c.end_ns - c.start_ns) / 1e9:.9f}s'),
             _line('Start', _time(c.start_ns)), _line('End', _time(c.end_ns)),
             _line('Messages', str(c.message_count))]
    rows = topic_rows(mcap_file)
    for i, row in enumerate(rows):
        lines.append(_line('Topic information' if i == 0 else '',
                           f"Topic: {row['topic']} | Type: {row['type']} | Count: "
                           f"{row['count']} | Serialization Format: "
                           f"{row['serialization_format']} | Rate: {row['rate_hz']:.1f} Hz"))
    if not rows:
        lines.append(_line('Topic information', ''))
    lines += [_line('Service', '0'), _line('Service information', ''), '']
    warning = mcap_file.unfinished_warning()
    state = ('finished (summary, index and footer)' if warning is None
             else ('DAMAGED: ' if c.damage else 'UNFINISHED: ') + warning)
    lines.append(_line('File state', state))
    run = dict(mcap_file.metadata.get('run', {}))
    lines.append(_line('Time mode', run.pop('time_mode', 'unknown (no run metadata)')))
    lines.append(_line('Git revision', run.pop('git_revision', 'unknown')))
    if run:
        lines.append(_line('Run metadata', ', '.join(f'{k} {v}' for k, v in sorted(run.items()))))
    params = mcap_file.metadata.get('run_parameters', {}).get('yaml')
    if params:
        lines.append(_line('Run parameters', ''))
        lines += ['  ' + line for line in params.rstrip('\n').splitlines()]
    return '\n'.join(lines) + '\n'


def _ros_distro(mcap_file: McapFile) -> str:
    """Return the distro of the rosbag2 record ('jazzy'), or what is known without it."""
    text = mcap_file.metadata.get('rosbag2', {}).get('serialized_metadata', '')
    for line in text.splitlines():
        if line.startswith('ros_distro:'):
            return line.split(':', 1)[1].strip()
    return 'unknown (no rosbag2 record)'
