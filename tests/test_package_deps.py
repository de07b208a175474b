"""Each package.xml declares exactly what its package imports; dependencies run one way.

The packages depend on each other one way only (docs/architecture.md); no ROS is started.
"""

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
    'ament_index_python': 'ament_index_python',
    'launch': 'launch', 'launch_ros': 'launch_ros', 'lifecycle_msgs': 'lifecycle_msgs',
    'numpy': 'python3-numpy', 'yaml': 'python3-yaml', 'ruamel': 'python3-ruamel.yaml',
    'matplotlib': 'python3-matplotlib', 'scipy': 'python3-scipy', 'tqdm': 'python3-tqdm',
    'dask': 'python3-dask', 'distributed': 'python3-distributed', 'numba': 'python3-numba',
    'pytest': 'python3-pytest', 'hypothesis': 'python3-hypothesis',
    'mcap': None, 'mcap_ros2': None, 'rosbags': None, 'foxglove': None,
}
PYPI_NAMES = {'mcap': 'mcap', 'mcap_ros2': 'mcap-ros2-support', 'rosbags': 'rosbags',
              'foxglove': 'foxglove-sdk'}
# the project's Python packages, floor by floor, and what each may import of the others
# (every package may import truss_msgs): the arrows of docs/architecture.md
LAYERS = {
    'truss_runtime': set(),
    'truss_plant': {'truss_runtime'},
    'fuzzy_fl_controller': {'truss_runtime', 'truss_plant'},
    'truss_recording': {'truss_runtime'},
    'truss_studies': {'truss_runtime', 'truss_plant', 'fuzzy_fl_controller', 'truss_recording'},
    'truss_live': {'truss_runtime', 'truss_recording'},
    'truss_bringup': {'truss_runtime', 'truss_plant', 'fuzzy_fl_controller', 'truss_recording',
                      'truss_studies', 'truss_live'},
    'truss_bench': {'truss_runtime', 'truss_plant', 'fuzzy_fl_controller', 'truss_recording',
                    'truss_studies', 'truss_bringup'},
}
PACKAGES = tuple(LAYERS)
ROSDEP_KEYS.update({name: name for name in PACKAGES})
# fuzzy_fl_controller may import only the plant's pure core (truss_plant.core) and its
# parameter lists (truss_plant.parameters)
PLANT_PARTS_FOR_THE_CONTROLLER = ('truss_plant.core', 'truss_plant.parameters')


def dotted_imports_of(paths):
    """{dotted module imported: [file, ...]} of the Python files under ``paths``."""
    found = {}
    for path in paths:
        for file in sorted(Path(path).rglob('*.py')):
            for node in ast.walk(ast.parse(file.read_text(encoding='utf-8'))):
                if isinstance(node, ast.Import):
                    modules = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    modules = [node.module]
                else:
                    continue
                for module in modules:
                    found.setdefault(module, []).append(str(file.relative_to(ROOT)))
    return found


def imports_of(paths):
    """Top-level names imported by the Python files under ``paths`` (stdlib excluded)."""
    names = {m.split('.')[0] for m in dotted_imports_of(paths)}
    return {n for n in names if n not in sys.stdlib_module_names}


def test_every_package_under_src_is_listed_in_its_layer():
    found = {p.name for p in Path(ROOT, 'src').iterdir() if (p / 'setup.py').is_file()}
    assert found == set(PACKAGES)


@pytest.mark.parametrize('package', PACKAGES)
def test_a_package_imports_only_the_packages_below_it(package):
    src = Path(ROOT, 'src', package)
    own = set(PACKAGES) | {'truss_msgs'}
    for module, files in dotted_imports_of([src / package, src / 'launch', src / 'test']).items():
        top = module.split('.')[0]
        if top in own and top != package:
            assert top in LAYERS[package] | {'truss_msgs'}, \
                f'{files[0]} imports {module}: {package} may import {sorted(LAYERS[package])}'
            if package == 'fuzzy_fl_controller' and top == 'truss_plant':
                assert module.startswith(PLANT_PARTS_FOR_THE_CONTROLLER), \
                    f'{files[0]} imports {module}: the controller uses only the plant core'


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
    # truss_msgs may be declared without an import: its types reach a package through the
    # topic contract (truss_runtime.contract.Topic.msg_class) and its .msg files through the
    # ament index (the recorder's type store)
    unused = exec_depends - keys - {'truss_msgs'}
    assert not unused, f'{package}/package.xml declares {sorted(unused)}, which it does not import'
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
