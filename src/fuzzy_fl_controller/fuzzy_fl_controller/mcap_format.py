"""The rosbag2 flavour of MCAP, as rosbag2's MCAP storage plugin writes and reads it.

Profile ``ros2``; schemas ``ros2msg`` with the full definition text (each nested type after a
line of 80 ``=`` and ``MSG: pkg/Type``); messages ``cdr``; channel metadata
``offered_qos_profiles`` (YAML, rosbag2 metadata version 9 style); a metadata record
``rosbag2`` with ``serialized_metadata`` written at the end. The message definitions and
hashes come from the ``rosbags`` type store, with this project's own types registered from
the installed ``.msg`` files.
"""

import glob
import os
from io import StringIO
from typing import Dict, List, Sequence

from rosbags.rosbag2.metadata import (Qos, QosDurability, QosHistory, QosLiveliness,
                                      QosReliability, QosTime, dump_qos_v9)
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from ruamel.yaml import YAML

ROSBAG2_VERSION = 9   # the bag metadata version of ROS 2 Jazzy's rosbag2

TRUSS_TOPIC_TYPES = {
    '/truss/state': 'truss_msgs/msg/TrussState',
    '/truss/force_command': 'truss_msgs/msg/ForceCommand',
    '/truss/controller_status': 'truss_msgs/msg/ControllerStatus',
    '/clock': 'rosgraph_msgs/msg/Clock',
}


def truss_typestore(msg_dir: str = None):
    """rosbags type store of ROS 2 Jazzy plus the truss_msgs types."""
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
    """A rosbags Qos record (names as in rosbag2: keep_last, reliable, volatile, ...)."""
    forever = QosTime(sec=9223372036, nsec=854775807)
    return Qos(history=QosHistory[history.upper()], depth=depth,
               reliability=QosReliability[reliability.upper()],
               durability=QosDurability[durability.upper()], deadline=forever,
               lifespan=forever, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=forever, avoid_ros_namespace_conventions=False)


def offered_qos_yaml(profiles: Sequence[Qos]) -> str:
    """Channel metadata value ``offered_qos_profiles``."""
    return _yaml_dump(dump_qos_v9(list(profiles)))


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
