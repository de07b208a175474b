"""Each package.xml declares what its package imports (issue 12, section 4); no ROS started."""

import ast
from pathlib import Path
import sys
import xml.etree.ElementTree as ET

import pytest

from conftest import ROOT

# top-level import -> rosdep key (a ROS package's own name), or None: no rosdep key, the
# package comes from PyPI through requirements.txt and package.xml says so in a comment
ROSDEP_KEYS = {
    'rclpy': 'rclpy', 'rcl_interfaces': 'rcl_interfaces',
    'builtin_interfaces': 'builtin_interfaces', 'diagnostic_msgs': 'diagnostic_msgs',
    'rosgraph_msgs': 'rosgraph_msgs', 'std_msgs': 'std_msgs', 'truss_msgs': 'truss_msgs',
    'truss_plant': 'truss_plant', 'ament_index_python': 'ament_index_python',
    'launch': 'launch', 'launch_ros': 'launch_ros', 'lifecycle_msgs': 'lifecycle_msgs',
    'numpy': 'python3-numpy', 'yaml': 'python3-yaml', 'ruamel': 'python3-ruamel.yaml',
    'matplotlib': 'python3-matplotlib', 'scipy': 'python3-scipy', 'tqdm': 'python3-tqdm',
    'dask': 'python3-dask', 'distributed': 'python3-distributed', 'numba': 'python3-numba',
    'pytest': 'python3-pytest', 'hypothesis': 'python3-hypothesis',
    'mcap': None, 'mcap_ros2': None, 'rosbags': None, 'foxglove': None,
}
PYPI_NAMES = {'mcap': 'mcap', 'mcap_ros2': 'mcap-ros2-support', 'rosbags': 'rosbags',
              'foxglove': 'foxglove-sdk'}
PACKAGES = ('fuzzy_fl_controller', 'truss_plant')


def imports_of(paths):
    """Top-level names imported by the Python files under ``paths`` (stdlib excluded)."""
    names = set()
    for path in paths:
        for file in sorted(Path(path).rglob('*.py')):
            for node in ast.walk(ast.parse(file.read_text(encoding='utf-8'))):
                if isinstance(node, ast.Import):
                    names.update(a.name.split('.')[0] for a in node.names)
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    names.add(node.module.split('.')[0])
    return {n for n in names if n not in sys.stdlib_module_names}


def declared(package, tag):
    root = ET.parse(Path(ROOT, 'src', package, 'package.xml')).getroot()
    return {e.text for e in root.iter(tag)}


@pytest.mark.parametrize('package', PACKAGES)
def test_package_xml_declares_every_import_and_nothing_unused(package):
    src = Path(ROOT, 'src', package)
    run_imports = imports_of([src / package, src / 'launch']) - {package}
    unknown = sorted(run_imports - set(ROSDEP_KEYS))
    assert not unknown, f'{package} imports {unknown}: add each to package.xml and ROSDEP_KEYS'
    keys = {ROSDEP_KEYS[n] for n in run_imports if ROSDEP_KEYS[n]}
    exec_depends = declared(package, 'exec_depend')
    assert keys <= exec_depends, f'{package}/package.xml lacks {sorted(keys - exec_depends)}'
    assert exec_depends <= keys, (f'{package}/package.xml declares {sorted(exec_depends - keys)}'
                                  ', which it does not import')
    test_keys = {ROSDEP_KEYS.get(n) for n in imports_of([src / 'test'])} - keys - {package,
                                                                                   None}
    assert test_keys <= declared(package, 'test_depend') | exec_depends, \
        f'{package}/package.xml lacks test_depend {sorted(test_keys)}'


@pytest.mark.parametrize('package', PACKAGES)
def test_imports_without_a_rosdep_key_come_from_requirements(package):
    src = Path(ROOT, 'src', package)
    pip_only = sorted(n for n in imports_of([src / package]) if ROSDEP_KEYS.get(n, 0) is None)
    requirements = Path(ROOT, 'requirements.txt').read_text()
    xml = Path(src, 'package.xml').read_text()
    for name in pip_only:
        assert f'\n{PYPI_NAMES[name]}' in requirements, f'{PYPI_NAMES[name]} not in requirements'
        assert PYPI_NAMES[name] in xml, f'{package}/package.xml does not mention {name}'
