"""Workspace/environment checks: run via scripts/test (after scripts/setup).

These verify the plumbing rather than the numerics: generated truss_msgs
types, ament index registration of the three packages, safe ROS discovery
settings, Jazzy pins of the ros-* wheels, and an in-process rclpy round trip.
"""

import os
import re
import time
import uuid
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('truss_msgs', 'truss_plant', 'fuzzy_fl_controller')

EXPECTED_FIELDS = {
    'TrussState': {
        'header': 'std_msgs/Header',
        'step': 'uint64',
        'tau': 'double',
        'x': 'double',
        'x_dot': 'double',
        'force': 'double',
        'command_requested': 'boolean',
    },
    'ForceCommand': {
        'header': 'std_msgs/Header',
        'step': 'uint64',
        'force': 'double',
    },
    'ControllerStatus': {
        'header': 'std_msgs/Header',
        'step': 'uint64',
        'mode': 'string',
        'error': 'double',
        'error_dot': 'double',
        's': 'double',
        'disturbance_estimate': 'double',
        'activations': 'sequence<double>',
        'rule_outputs': 'sequence<double>',
        'force_unsaturated': 'double',
        'force': 'double',
        'saturated': 'boolean',
        'fault': 'string',
    },
}


@pytest.mark.parametrize('name', sorted(EXPECTED_FIELDS))
def test_message_fields(name):
    import truss_msgs.msg

    cls = getattr(truss_msgs.msg, name)
    fields = cls.get_fields_and_field_types()
    # Same names, same types, same order as documented in the .msg file.
    assert list(fields.items()) == list(EXPECTED_FIELDS[name].items())
    msg = cls()
    assert msg.header.stamp.sec == 0
    assert msg.step == 0


def test_message_field_values_roundtrip():
    from truss_msgs.msg import ControllerStatus

    msg = ControllerStatus()
    msg.step = 2**64 - 1
    msg.mode = 'adaptive'
    msg.activations = [0.25, 0.75]
    msg.rule_outputs = [-1.0, 2.0]
    msg.saturated = True
    assert msg.step == 2**64 - 1
    assert list(msg.activations) == [0.25, 0.75]
    assert list(msg.rule_outputs) == [-1.0, 2.0]
    assert msg.mode == 'adaptive' and msg.saturated is True


@pytest.mark.parametrize('pkg', PACKAGES)
def test_packages_in_ament_index(pkg):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    prefix = Path(get_package_prefix(pkg)).resolve()
    assert prefix == (ROOT / 'install' / pkg).resolve()
    assert (Path(get_package_share_directory(pkg)) / 'package.xml').is_file()


def test_underlay_on_prefix_paths():
    venv = (ROOT / '.venv').resolve()
    for var in ('AMENT_PREFIX_PATH', 'CMAKE_PREFIX_PATH'):
        entries = [Path(p).resolve() for p in os.environ.get(var, '').split(':') if p]
        assert venv in entries, f'{var} does not contain {venv}'
    assert os.environ.get('TRUSS_FUZZY_FL_ROOT') == str(ROOT)


def test_ros_discovery_is_local_and_private():
    assert os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST'
    domain = os.environ.get('ROS_DOMAIN_ID', '')
    assert domain.isdigit(), f'ROS_DOMAIN_ID={domain!r}'
    assert 0 < int(domain) <= 232
    assert os.environ.get('RMW_IMPLEMENTATION') == 'rmw_fastrtps_cpp'


def _canon(name):
    return re.sub(r'[-_.]+', '-', name).lower()


def _constraints():
    pins = {}
    for raw in (ROOT / 'constraints.txt').read_text().splitlines():
        line = raw.split('#', 1)[0].strip()
        if line:
            name, sep, version = line.partition('==')
            assert sep, f'constraints.txt: not an exact pin: {raw!r}'
            pins[_canon(name.strip())] = version.strip()
    return pins


def test_ros_distributions_match_constraints():
    pins = _constraints()
    installed = {}
    for dist in metadata.distributions():
        name = _canon(dist.metadata['Name'] or '')
        if name.startswith('ros-'):
            installed.setdefault(name, dist.version)
    assert len(installed) > 50, 'expected the ROS 2 Jazzy wheels to be installed'
    mismatched = {n: (v, pins.get(n)) for n, v in installed.items() if pins.get(n) != v}
    assert not mismatched, f'installed vs pinned: {mismatched}'
    assert installed['ros-rclpy'].startswith('7.1.')    # Jazzy's rclpy series
    assert installed['ros-rcutils'].startswith('6.7.')  # Jazzy, not Kilted (6.9.x)


def test_venv_cmake_exports_patched():
    share = ROOT / '.venv' / 'share'
    offenders = [str(p) for p in share.glob('*/cmake/*.cmake') if '/opt/python/' in p.read_text()]
    assert not offenders, offenders


def test_rclpy_pubsub_roundtrip():
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from truss_msgs.msg import TrussState

    context = Context()
    rclpy.init(args=[], context=context)
    try:
        node = rclpy.create_node(f'workspace_test_{uuid.uuid4().hex[:8]}', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        topic = f'/workspace_test_{uuid.uuid4().hex}/state'
        received = []
        node.create_subscription(TrussState, topic, received.append, 10)
        pub = node.create_publisher(TrussState, topic, 10)

        out = TrussState()
        out.header.stamp.sec = 12
        out.header.frame_id = 'truss'
        out.step = 123
        out.tau = 1.23
        out.x = -0.5
        out.x_dot = 0.25
        out.force = 3.0

        deadline = time.monotonic() + 15.0
        while not received and time.monotonic() < deadline:
            if pub.get_subscription_count() > 0:
                pub.publish(out)
            executor.spin_once(timeout_sec=0.1)
        assert received, 'TrussState was not received within 15 s'
        got = received[0]
        assert got == out
        assert (got.step, got.tau, got.x, got.x_dot, got.force) == (123, 1.23, -0.5, 0.25, 3.0)
        assert got.header.frame_id == 'truss' and got.header.stamp.sec == 12

        executor.remove_node(node)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert not context.ok()
