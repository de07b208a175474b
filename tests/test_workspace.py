"""The workspace's plumbing: what scripts/setup builds and what scripts/env.sh sets up.

Generated truss_msgs types, every package in the ament index, ``scripts/env.sh`` in a clean
shell (``env -i``) and beside another Python environment, ``scripts/setup`` a no-op when
nothing changed whatever ``python3`` is first on ``PATH``, the scripts on the project's own
interpreter, Jazzy pins of the ros-* wheels, and an in-process rclpy round trip.
"""

from importlib import metadata
import json
import os
from pathlib import Path
import re
import shlex
import shutil
import subprocess
import sys
import time
import uuid

import pytest

ROOT = Path(__file__).resolve().parents[1]
VENV = ROOT / '.venv'
PACKAGES = sorted(p.parent.name for p in (ROOT / 'src').glob('*/package.xml'))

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
        'term_names': 'sequence<string>',
        'terms': 'sequence<double>',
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


# ---------------------------------------------------------------- scripts/env.sh
REPORT = """
import json, os, sys
from ament_index_python.packages import get_package_prefix
import truss_msgs.msg
print(json.dumps({'prefix': sys.prefix, 'env': dict(os.environ),
                  'plant_prefix': get_package_prefix('truss_plant')}))
"""


def source_env(env, *then):
    """Source scripts/env.sh in bash with exactly ``env``, then run the commands ``then``.

    Under ``set -euo pipefail``; returns their output.
    """
    script = 'set -euo pipefail; source scripts/env.sh; ' + '; '.join(then)
    out = subprocess.run([shutil.which('bash'), '-c', script], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout


def clean_env(**extra):
    """Make the environment of a fresh login: HOME and a system PATH, nothing of ROS."""
    return {'HOME': os.environ.get('HOME', '/root'), 'PATH': '/usr/bin:/bin', **extra}


def report(env):
    """Report what python (as PATH finds it) sees after sourcing env.sh in ``env``."""
    return json.loads(source_env(env, f"python -c {shlex.quote(REPORT)}").splitlines()[-1])


def test_env_sh_in_a_clean_shell_sets_up_the_workspace():
    seen = report(clean_env())
    env = seen['env']
    assert Path(seen['prefix']).resolve() == VENV.resolve()          # the project's python
    assert Path(seen['plant_prefix']).resolve() == (ROOT / 'install' / 'truss_plant').resolve()
    ament = [Path(p).resolve() for p in env['AMENT_PREFIX_PATH'].split(':')]
    assert VENV.resolve() in ament
    assert {(ROOT / 'install' / p).resolve() for p in PACKAGES} <= set(ament)
    assert VENV.resolve() in [Path(p).resolve() for p in env['CMAKE_PREFIX_PATH'].split(':')]
    assert env['TRUSS_FUZZY_FL_ROOT'] == str(ROOT)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['ROS_DOMAIN_ID'] == '77'
    assert env['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(ROOT / 'config' / 'fastdds_profiles.xml')
    assert Path(env['FASTRTPS_DEFAULT_PROFILES_FILE']).is_file()
    assert env['ROS_LOG_DIR'] == str(ROOT / 'log' / 'ros')


def test_env_sh_keeps_what_the_user_set():
    env = report(clean_env(ROS_DOMAIN_ID='5', ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
                           FASTRTPS_DEFAULT_PROFILES_FILE='/etc/mine.xml'))['env']
    assert (env['ROS_DOMAIN_ID'], env['ROS_AUTOMATIC_DISCOVERY_RANGE'],
            env['FASTRTPS_DEFAULT_PROFILES_FILE']) == ('5', 'SUBNET', '/etc/mine.xml')


def other_python(tmp_path):
    """Make a directory with the ``python`` and ``python3`` of another environment.

    They are the base interpreter of .venv under another path, as another venv's would be.
    """
    bin_dir = tmp_path / 'other' / 'bin'
    bin_dir.mkdir(parents=True)
    for name in ('python', 'python3'):
        (bin_dir / name).symlink_to(sys._base_executable)
    return bin_dir


def test_env_sh_puts_the_project_python_before_another_active_environment(tmp_path):
    other = other_python(tmp_path)
    env = clean_env(PATH=f'{other}:{VENV}/bin:/usr/bin:/bin', VIRTUAL_ENV=str(VENV))
    out = source_env(env, 'command -v python', 'source scripts/env.sh', 'echo "$PATH"')
    python, path = out.split()
    assert python == f'{VENV}/bin/python'
    assert path.split(':') == [f'{VENV}/bin', str(other), '/usr/bin', '/bin']


# ---------------------------------------------------------------- scripts/setup
def setup(env):
    out = subprocess.run([str(ROOT / 'scripts' / 'setup')], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=1200)
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout


def test_a_second_setup_is_a_no_op_whatever_python3_is_first_on_path(tmp_path):
    setup(dict(os.environ))                      # builds if anything changed, else a no-op
    assert setup(dict(os.environ)).splitlines()[-1].startswith('setup: up to date')
    other = other_python(tmp_path)
    env = dict(os.environ, PATH=f"{other}:{os.environ['PATH']}", VIRTUAL_ENV=str(other.parent))
    started = time.monotonic()
    assert setup(env).splitlines()[-1].startswith('setup: up to date')
    assert time.monotonic() - started < 30


def test_the_scripts_run_the_project_python_whatever_is_first_on_path(tmp_path):
    broken = tmp_path / 'broken'
    broken.mkdir()
    for name in ('python', 'python3'):
        (broken / name).write_text('#!/bin/sh\necho "the wrong python" >&2\nexit 97\n')
        (broken / name).chmod(0o755)
    env = dict(os.environ, PATH=f"{broken}:{os.environ['PATH']}")
    info = subprocess.run([str(ROOT / 'scripts' / 'info'), '--help'], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert info.returncode == 0 and 'usage: info' in info.stdout, info.stderr
    test = subprocess.run([str(ROOT / 'scripts' / 'test'), '--version'], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert test.returncode == 0 and 'pytest' in test.stdout + test.stderr, test.stderr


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
