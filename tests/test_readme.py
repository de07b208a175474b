"""The README is the front door: its parameter table and commands must stay true."""

import os

import pytest
from truss_bringup.param_table import BEGIN, END, table
from fuzzy_fl_controller.core.control_law import CONTROLLER_PARAMS
from truss_plant.core.model import PLANT_PARAMS
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _readme():
    with open(os.path.join(ROOT, 'README.md'), encoding='utf-8') as f:
        return f.read()


def test_parameter_table_matches_the_specifications():
    text = _readme()
    block = text[text.index(BEGIN):text.index(END) + len(END)]
    assert block == table(), \
        'regenerate: python -m truss_bringup.param_table README.md'


def test_regenerating_the_table_replaces_only_the_block_and_a_failure_loses_nothing(
        tmp_path, monkeypatch):
    from truss_bringup import param_table
    path = tmp_path / 'README.md'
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
    assert sorted(os.listdir(tmp_path)) == ['README.md']


def test_every_nodes_parameters_are_in_the_table():
    from truss_live.live_bridge import LIVE_BRIDGE_PARAMS
    from fuzzy_fl_controller.parameters import CONTROLLER_NODE_PARAMS
    from truss_recording.recorder_node import RECORDER_PARAMS
    from truss_plant.parameters import DRIVER_NODE_PARAMS
    block = table()
    for spec in DRIVER_NODE_PARAMS + CONTROLLER_NODE_PARAMS + RECORDER_PARAMS + \
            LIVE_BRIDGE_PARAMS:
        assert f'| `{spec.name}` |' in block, spec.name


def test_readme_shows_the_two_commands_and_they_exist():
    text = _readme()
    for cmd in ('scripts/demo', 'scripts/test'):
        assert cmd in text
        assert os.access(os.path.join(ROOT, cmd), os.X_OK)


def test_paper_yaml_sets_every_model_and_controller_parameter():
    with open(os.path.join(ROOT, 'config', 'paper.yaml'), encoding='utf-8') as f:
        doc = yaml.safe_load(f)
    plant = {**doc['/**']['ros__parameters'], **doc['truss_plant']['ros__parameters']}
    ctl = {**doc['/**']['ros__parameters'], **doc['fuzzy_fl_controller']['ros__parameters']}
    assert {s.name for s in PLANT_PARAMS} <= set(plant)
    assert {s.name for s in CONTROLLER_PARAMS} <= set(ctl)
