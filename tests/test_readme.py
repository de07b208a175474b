"""The README is the front door: its parameter table and commands must stay true."""

import os

from fuzzy_fl_controller.tools.param_table import BEGIN, END, table
from fuzzy_fl_controller.control_law import CONTROLLER_PARAMS
from truss_plant.model import PLANT_PARAMS
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _readme():
    with open(os.path.join(ROOT, 'README.md'), encoding='utf-8') as f:
        return f.read()


def test_parameter_table_matches_the_specifications():
    text = _readme()
    block = text[text.index(BEGIN):text.index(END) + len(END)]
    assert block == table(), \
        'regenerate: python -m fuzzy_fl_controller.tools.param_table README.md'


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
