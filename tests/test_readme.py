"""The README and the docs say what the installed workspace does.

The commands they show exist (scripts, ``ros2 run`` executables in the packages' entry
points, launch files), the package table names each package's executables, the moved names
of ``fuzzy_fl_controller`` run their new homes, the topic table is the contract of
``truss_runtime.contract``, the demo's table is what the paper case computes, and the
parameter reference is the one the specifications generate.
"""

import os
import re
import subprocess

import pytest

from fuzzy_fl_controller.core.controller import controller_params
from truss_bringup.param_table import BEGIN, END, table
from truss_plant.core.model import PLANT_PARAMS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PARAMETERS_DOC = os.path.join(ROOT, 'docs', 'parameters.md')
README_MAX_LINES = 192          # the front door stays short (a demo row per law): details to docs/


def _read(path):
    with open(path, encoding='utf-8') as f:
        return f.read()


def _readme():
    return _read(os.path.join(ROOT, 'README.md'))


def _documents():
    docs = os.path.join(ROOT, 'docs')
    return [_readme()] + [_read(os.path.join(docs, f)) for f in sorted(os.listdir(docs))
                          if f.endswith('.md')]


def _section(text, heading):
    """Cut the text under the heading ``heading`` (up to the next heading of its level)."""
    level = heading.split(' ')[0]
    start = text.index(heading + '\n')
    end = text.find('\n' + level + ' ', start + len(heading))
    return text[start:end if end >= 0 else len(text)]


def _table_rows(text):
    """Split the body rows of the first Markdown table in ``text`` into stripped cells."""
    lines = [line for line in text.splitlines() if line.startswith('|')]
    return [[c.strip() for c in line.strip('|').split('|')] for line in lines[2:]]


def _code(cell):
    """List the names in backticks of a table cell."""
    return re.findall(r'`([^`]+)`', cell)


def _console_scripts(package):
    from importlib import metadata
    return {e.name for e in metadata.distribution(package).entry_points
            if e.group == 'console_scripts'}


# ---------------------------------------------------------------- the parameter reference
def test_the_parameter_reference_matches_the_specifications():
    text = _read(PARAMETERS_DOC)
    block = text[text.index(BEGIN):text.index(END) + len(END)]
    assert block == table(), \
        'regenerate: python -m truss_bringup.param_table docs/parameters.md'


def test_regenerating_the_table_replaces_only_the_block_and_a_failure_loses_nothing(
        tmp_path, monkeypatch):
    from truss_bringup import param_table
    path = tmp_path / 'parameters.md'
    original = f'intro\n{BEGIN}\nold table\n{END}\noutro\n'
    path.write_text(original, encoding='utf-8')
    param_table.update(str(path))
    assert path.read_text(encoding='utf-8') == f'intro\n{table()}\noutro\n'

    def broken():
        raise ValueError('a spec the table cannot show')
    path.write_text(original, encoding='utf-8')
    monkeypatch.setattr(param_table, 'table', broken)
    with pytest.raises(ValueError, match='a spec the table cannot show'):
        param_table.update(str(path))
    assert path.read_text(encoding='utf-8') == original
    assert sorted(os.listdir(tmp_path)) == ['parameters.md']


def _all_node_specs():
    from fuzzy_fl_controller.parameters import controller_node_params
    from truss_live.live_bridge import LIVE_BRIDGE_PARAMS
    from truss_plant.parameters import DRIVER_NODE_PARAMS
    from truss_recording.recorder_node import RECORDER_PARAMS
    return (DRIVER_NODE_PARAMS + controller_node_params(builtin_only=True) + RECORDER_PARAMS
            + LIVE_BRIDGE_PARAMS)


def test_every_nodes_parameters_are_in_the_table():
    block = table()
    for spec in _all_node_specs():
        assert f'| `{spec.name}` |' in block, spec.name


def test_the_table_shows_integers_as_integers():
    from truss_runtime.params import INTEGER
    rows = {(r[0], r[1]): r for r in _table_rows(table().replace(BEGIN, '').replace(END, ''))}
    integers = [s for s in _all_node_specs() if s.type == INTEGER]
    assert any(s.name == 'chunk_size' for s in integers)
    for spec in integers:
        row = next(r for (node, name), r in rows.items() if name == f'`{spec.name}`')
        assert row[4] == f'`{spec.default}`', row
        bounds = [b for b in (spec.minimum, spec.maximum) if b is not None]
        assert re.findall(r'-?\d[\d.e+]*', row[5]) == [str(int(b)) for b in bounds], row


# ---------------------------------------------------------------- commands and executables
def test_every_script_the_documents_show_exists():
    names = set()
    for text in _documents():
        names |= set(re.findall(r'\bscripts/([\w.-]+)', text))
    assert {'demo', 'test', 'setup', 'env.sh', 'check_plant'} <= names
    for name in names:
        path = os.path.join(ROOT, 'scripts', name)
        assert os.path.isfile(path), path
        assert name.endswith('.sh') or os.access(path, os.X_OK), f'{path} is not executable'


def test_every_ros2_run_and_launch_the_documents_show_is_installed():
    from ament_index_python.packages import get_package_share_directory

    from truss_runtime.processes import find_executable
    runs, launches = set(), set()
    for text in _documents():
        runs |= set(re.findall(r'ros2 run (\w+) (\w+)', text))
        launches |= set(re.findall(r'ros2 launch (\w+) ([\w.]+)', text))
    assert ('truss_plant', 'plant_node') in runs
    assert ('truss_bringup', 'experiment.launch.py') in launches
    for package, executable in runs:
        assert executable in _console_scripts(package), (package, executable)
        find_executable(package, executable)       # as ros2 run finds it
    for package, launch_file in launches:
        assert os.path.isfile(os.path.join(get_package_share_directory(package), 'launch',
                                           launch_file)), (package, launch_file)


def test_the_package_table_names_every_package_and_its_executables():
    from fuzzy_fl_controller.moved import NEW_HOMES
    rows = _table_rows(_section(_readme(), '## Packages'))
    listed = {_code(r[0])[0]: set(_code(r[2])) for r in rows}
    packages = {p for p in os.listdir(os.path.join(ROOT, 'src'))
                if os.path.isfile(os.path.join(ROOT, 'src', p, 'package.xml'))}
    assert set(listed) == packages
    for package, executables in listed.items():
        if package == 'truss_msgs':
            assert executables == set()
            continue
        installed = _console_scripts(package)
        if package == 'fuzzy_fl_controller':
            installed -= set(NEW_HOMES)             # the names that moved, listed at home
        assert executables == installed, package


def test_every_moved_name_runs_its_new_home():
    from fuzzy_fl_controller.moved import NEW_HOMES
    from truss_runtime.processes import find_executable
    rows = _table_rows(_section(_readme(), '## Packages'))
    listed = {_code(r[0])[0]: set(_code(r[2])) for r in rows}
    aliases = _console_scripts('fuzzy_fl_controller')
    for name, home in NEW_HOMES.items():
        assert name in aliases and name in _console_scripts(home), name
        assert name in listed[home], f'the README does not name {home} as the home of {name}'
        find_executable(home, name)
    # one of them for real: the old name prints the new home's usage
    out = subprocess.run([find_executable('fuzzy_fl_controller', 'info'), '--help'],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and 'usage: info' in out.stdout, out.stderr


def test_the_old_launch_file_includes_the_new_one():
    from ament_index_python.packages import get_package_share_directory
    old = os.path.join(get_package_share_directory('fuzzy_fl_controller'), 'launch',
                       'experiment.launch.py')
    assert "get_package_share_directory('truss_bringup')" in _read(old)
    assert 'IncludeLaunchDescription' in _read(old)


# ---------------------------------------------------------------- the topic contract
def contract_topics():
    """Map each topic of truss_runtime.contract to (ROS type name, QoS profile)."""
    from truss_runtime import contract
    return {t.name: (t.type_name, t.qos) for t in contract.TOPICS}


def qos_text(profile):
    """Write a QoS profile in the words of the README's table."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
    reliability = {ReliabilityPolicy.RELIABLE: 'reliable',
                   ReliabilityPolicy.BEST_EFFORT: 'best effort'}[profile.reliability]
    history = ('keep all' if profile.history == HistoryPolicy.KEEP_ALL
               else f'keep last {profile.depth}')
    durability = {DurabilityPolicy.VOLATILE: 'volatile',
                  DurabilityPolicy.TRANSIENT_LOCAL: 'transient local'}[profile.durability]
    return f'{reliability}, {history}, {durability}'


def test_the_topic_table_is_the_contract():
    import importlib

    from truss_runtime import contract
    rows = _table_rows(_section(_readme(), '## Topic contract'))
    documented = {_code(r[0])[0]: (_code(r[1])[0], r[4].split(' (')[0]) for r in rows}
    expected = contract_topics()
    assert set(documented) == set(expected)
    for name, (type_name, profile) in expected.items():
        assert documented[name] == (type_name, qos_text(profile)), name
        package, _, message = type_name.partition('/msg/')
        assert hasattr(importlib.import_module(f'{package}.msg'), message), type_name
    state_row = next(r for r in rows if _code(r[0])[0] == contract.STATE.name)
    assert f'the controller reads {qos_text(contract.LATEST_QOS).split(", ")[1]}' \
        in state_row[4]


# ---------------------------------------------------------------- what the demo prints
def test_the_demo_table_is_what_the_paper_case_computes():
    """The demo runs the paper case in lockstep, bit for bit the offline core's run."""
    from fuzzy_fl_controller.core.closed_loop import simulate
    from fuzzy_fl_controller.core.laws import registry
    from fuzzy_fl_controller.core.metrics import compute_metrics
    from truss_studies.scenario import load_scenario
    from truss_studies.tools.compare import format_table
    text = _section(_readme(), '## Two commands')
    documented = {r[0]: r[1:] for r in _table_rows(text)}
    assert list(documented) == list(registry.BUILTIN)       # the demo runs every law
    metrics = {}
    for mode in documented:
        plant, controller, _ = load_scenario(os.path.join(ROOT, 'config', 'paper.yaml'),
                                             [f"fuzzy_fl_controller.mode='{mode}'"])
        run = simulate(plant, controller, 40)
        metrics[mode] = compute_metrics(run.x, run.force, controller.config.x_desired[0])
    printed = _table_rows(format_table(metrics))
    header = [c.strip() for c in format_table(metrics).splitlines()[0].strip('|').split('|')]
    for row in printed:
        mode, cells = row[0], dict(zip(header[1:], row[1:]))
        snaps = ' (snaps through)' if metrics[mode]['snap_through_count'] else ''
        assert documented[mode] == [cells['max_abs_error'] + snaps, cells['rms_error'],
                                    cells['mean_error']], mode


def test_the_readme_is_a_front_door():
    lines = _readme().splitlines()
    assert len(lines) <= README_MAX_LINES, f'README.md has {len(lines)} lines'
    for heading in ('## Two commands', '## Packages', '## With ROS 2', '## Topic contract',
                    '## Where to go next'):
        assert heading in lines, heading


def test_paper_yaml_sets_every_model_and_controller_parameter():
    """Every parameter, the laws' own too (nested maps: ``smc: {switching_gain: ...}``)."""
    from truss_runtime.param_files import load_parameter_file, node_parameters
    tree = load_parameter_file(os.path.join(ROOT, 'config', 'paper.yaml'))
    assert {s.name for s in PLANT_PARAMS} <= set(node_parameters(tree, 'truss_plant'))
    assert {s.name for s in controller_params(builtin_only=True)} <= \
        set(node_parameters(tree, 'fuzzy_fl_controller'))
