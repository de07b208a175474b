"""The rosbag2 flavour of MCAP, as rosbag2's MCAP storage plugin writes and reads it.

Profile ``ros2``; schemas ``ros2msg`` with the full definition text (each nested type after a
line of 80 ``=`` and ``MSG: pkg/Type``); messages ``cdr``; channel metadata
``offered_qos_profiles`` (YAML, rosbag2 metadata version 9 style); a metadata record
``rosbag2`` with ``serialized_metadata`` written at the end. The message definitions and
hashes come from the ``rosbags`` type store, with this project's own types registered from
the installed ``.msg`` files.

The one mapping between rclpy QoS profiles and rosbag2's QoS records is here too (the
profiles themselves are those of :mod:`truss_runtime.contract`): the recorder stores what
publishers offered (:func:`offered_qos`), replay adapts to it (:func:`replay_qos`), info
prints it (:func:`offers_from_yaml`).
"""

import glob
from io import StringIO
import os
from typing import Dict, List, Sequence

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2.metadata import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
    ReaderError,
    dump_qos_v9,
    parse_qos,
)
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from ruamel.yaml import YAML

ROSBAG2_VERSION = 9   # the bag metadata version of ROS 2 Jazzy's rosbag2


def truss_typestore(msg_dir: str = None):
    """Return the rosbags type store of ROS 2 Jazzy plus the truss_msgs types."""
    if msg_dir is None:
        from ament_index_python.packages import get_package_share_directory
        msg_dir = os.path.join(get_package_share_directory('truss_msgs'), 'msg')
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(glob.glob(os.path.join(msg_dir, '*.msg'))):
        name = f'truss_msgs/msg/{os.path.splitext(os.path.basename(path))[0]}'
        with open(path, encoding='utf-8') as f:
            types.update(get_types_from_msg(f.read(), name))
    store.register(types)
    return store


def type_hash(msgtype: str, definition: str) -> str:
    """Return the RIHS01 type description hash of ``msgtype``, as rosbag2 records it.

    ``definition`` is its full ros2msg text (the schema text of a recording, nested types
    included).
    """
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(definition, msgtype))
    return store.hash_rihs01(msgtype)


def schema_text(store, msgtype: str) -> str:
    """ros2msg definition of ``msgtype`` with every nested type appended."""
    text, _ = store.generate_msgdef(msgtype, ros_version=2)
    return text


def _yaml_dump(data) -> str:
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    out = StringIO()
    yaml.dump(data, out)
    return out.getvalue().strip()


def qos(history: str, depth: int, reliability: str, durability: str) -> Qos:
    """Return a rosbags Qos record (names as in rosbag2: keep_last, reliable, volatile...)."""
    forever = QosTime(sec=9223372036, nsec=854775807)
    return Qos(history=QosHistory[history.upper()], depth=depth,
               reliability=QosReliability[reliability.upper()],
               durability=QosDurability[durability.upper()], deadline=forever,
               lifespan=forever, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=forever, avoid_ros_namespace_conventions=False)


def offered_qos_yaml(profiles: Sequence[Qos]) -> str:
    """Channel metadata value ``offered_qos_profiles``."""
    return _yaml_dump(dump_qos_v9(list(profiles)))


def offers_from_yaml(text: str) -> List[Qos]:
    """Return the Qos records of an ``offered_qos_profiles`` value ([]: empty, unparseable)."""
    try:
        return list(parse_qos(text)) if text else []
    except (ReaderError, KeyError, TypeError, ValueError):
        return []


def offered_qos(profile: QoSProfile) -> Qos:
    """rosbag2's record of a publisher's offered rclpy QoSProfile."""
    history = 'keep_all' if profile.history == HistoryPolicy.KEEP_ALL else 'keep_last'
    reliability = ('best_effort' if profile.reliability == ReliabilityPolicy.BEST_EFFORT
                   else 'reliable')
    durability = ('transient_local' if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                  else 'volatile')
    return qos(history, profile.depth, reliability, durability)


def replay_qos(offered_yaml: str, fallback: QoSProfile) -> QoSProfile:
    """QoS for replaying a channel, from its ``offered_qos_profiles`` metadata.

    As rosbag2 adapts to the recorded offers: reliable only if every offer was reliable,
    transient local only if every offer was. The history and depth are those of the offers
    when they agree and are known (an rmw reports neither for remote publishers, which
    records as depth 0); otherwise ``fallback``'s history. No offers: ``fallback``.
    """
    offers = offers_from_yaml(offered_yaml)
    if not offers:
        return fallback
    reliable = all(o.reliability == QosReliability.RELIABLE for o in offers)
    transient = all(o.durability == QosDurability.TRANSIENT_LOCAL for o in offers)
    histories = {(o.history, o.depth) for o in offers}
    profile = QoSProfile(history=fallback.history, depth=fallback.depth,
                         reliability=(ReliabilityPolicy.RELIABLE if reliable
                                      else ReliabilityPolicy.BEST_EFFORT),
                         durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient
                                     else DurabilityPolicy.VOLATILE))
    if len(histories) == 1:
        history, depth = histories.pop()
        if history == QosHistory.KEEP_ALL:
            profile.history = HistoryPolicy.KEEP_ALL
        elif history == QosHistory.KEEP_LAST and depth > 0:
            profile.history, profile.depth = HistoryPolicy.KEEP_LAST, depth
    return profile


def rosbag2_serialized_metadata(file_name: str, start_ns: int, end_ns: int,
                                topics: List[Dict]) -> str:
    """``serialized_metadata`` of the ``rosbag2`` metadata record (bag info, version 9).

    ``topics``: dicts with name, type, qos (list of Qos), type_hash, count.
    """
    count = sum(t['count'] for t in topics)
    duration = max(0, end_ns - start_ns)
    info = {
        'version': ROSBAG2_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start_ns},
        'message_count': count,
        'topics_with_message_count': [
            {'topic_metadata': {'name': t['name'], 'type': t['type'],
                                'serialization_format': 'cdr',
                                'offered_qos_profiles': dump_qos_v9(list(t['qos'])),
                                'type_description_hash': t['type_hash']},
             'message_count': t['count']}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [file_name],
        'files': [{'path': file_name, 'starting_time': {'nanoseconds_since_epoch': start_ns},
                   'duration': {'nanoseconds': duration}, 'message_count': count}],
        'custom_data': {},
        'ros_distro': 'jazzy',
    }
    return _yaml_dump(info)
