"""A ``-p`` value that a parameter file overrules is found and named (no ROS graph needed)."""

import pytest

from truss_runtime.ros_params import (
    ParamRule,
    node_key_matches,
    ros_parameter_arguments,
    shadowed_parameters,
)

PAPER = """
/**:
  ros__parameters: {omega: 0.5, time_mode: lockstep}
truss_plant:
  ros__parameters: {gamma: 0.02, initial_state: [0.3, 0.0]}
fuzzy_fl_controller:
  ros__parameters: {mode: fuzzy}
"""


@pytest.fixture
def paper(tmp_path):
    path = tmp_path / 'paper.yaml'
    path.write_text(PAPER, encoding='utf-8')
    return str(path)


def test_only_the_ros_argument_sections_count_in_order():
    argv = ['plant_node', '-p', 'not:=ros', '--ros-args', '-r', '__ns:=/a', '-p', 'x:=1',
            '--params-file', 'f.yaml', '--log-level', 'debug', '-p', 'node:y:=[1, 2]', '--',
            '-p', 'z:=3', '--ros-args', '--param', 'w:=off']
    assert ros_parameter_arguments(argv) == [
        ParamRule(None, 'x', '1'), 'f.yaml', ParamRule('node', 'y', '[1, 2]'),
        ParamRule(None, 'w', 'off')]


@pytest.mark.parametrize('key, name, matches', [
    ('/**', '/rig_a/truss_plant', True),
    ('truss_plant', '/truss_plant', True),
    ('/truss_plant', '/truss_plant', True),
    ('truss_plant', '/rig_a/truss_plant', False),
    ('**/truss_plant', '/rig_a/truss_plant', True),
    ('**/truss_plant', '/truss_plant', True),
    ('*/truss_plant', '/rig_a/truss_plant', True),
    ('*/truss_plant', '/truss_plant', False),
    ('rig_a/*', '/rig_a/truss_plant', True),
    ('fuzzy_fl_controller', '/truss_plant', False),
])
def test_node_keys_follow_rcl(key, name, matches):
    assert node_key_matches(key, name) is matches


def test_a_node_entry_of_the_file_overrules_p_and_is_named(paper):
    argv = ['x', '--ros-args', '--params-file', paper, '-p', 'gamma:=0.03']
    warnings = shadowed_parameters(argv, '/truss_plant', {'gamma': 0.02, 'omega': 0.5})
    assert len(warnings) == 1
    assert warnings[0].startswith(f"-p gamma:=0.03 is ignored: {paper} sets gamma for "
                                  "'truss_plant'")
    assert 'the node uses gamma = 0.02' in warnings[0]
    assert '--set truss_plant.gamma=' in warnings[0]


def test_a_yaml_boolean_that_is_overruled_is_named(paper):
    argv = ['x', '--ros-args', '--params-file', paper, '-p', 'mode:=off']
    [warning] = shadowed_parameters(argv, '/fuzzy_fl_controller', {'mode': 'fuzzy'})
    assert warning.startswith('-p mode:=off is ignored')


def test_a_p_value_the_node_got_is_no_warning(paper):
    # after the file, /** values of the file and names it does not set go to -p; an array
    # compares by value; a rule naming the node wins over the node's entry
    argv = ['x', '--ros-args', '--params-file', paper, '-p', 'omega:=0.25', '-p',
            'periods:=2', '-p', 'initial_state:=[0.3, 0.0]', '-p', 'truss_plant:gamma:=0.03']
    overrides = {'omega': 0.25, 'periods': 2, 'initial_state': (0.3, 0.0), 'gamma': 0.03}
    assert shadowed_parameters(argv, '/truss_plant', overrides) == []


def test_a_file_after_p_overrules_its_wildcard_values_too(paper):
    argv = ['x', '--ros-args', '-p', 'omega:=0.25', '--params-file', paper]
    [warning] = shadowed_parameters(argv, '/truss_plant', {'omega': 0.5})
    assert warning.startswith(f"-p omega:=0.25 is ignored: {paper} sets omega for '/**'")


def test_under_a_namespace_the_root_entry_does_not_apply(paper):
    argv = ['x', '--ros-args', '--params-file', paper, '-p', 'gamma:=0.03', '-r',
            '__ns:=/rig_b']
    assert shadowed_parameters(argv, '/rig_b/truss_plant', {'gamma': 0.03}) == []


def test_a_rule_for_another_node_is_not_this_nodes(paper):
    argv = ['x', '--ros-args', '--params-file', paper, '-p', 'fuzzy_fl_controller:gamma:=1']
    assert shadowed_parameters(argv, '/truss_plant', {'gamma': 0.02}) == []
