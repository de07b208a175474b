"""ROS 2 parameter files and --set overrides as the offline tools read them."""

import pytest
import yaml

from truss_runtime.param_files import (
    ParameterFileError,
    apply_overrides,
    load_parameter_file,
    node_parameters,
    parse_parameter_tree,
    to_parameter_yaml,
)


def test_wildcard_applies_to_every_node_and_node_entry_wins(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('/**:\n  ros__parameters: {omega: 0.5, xi: 0.1}\n'
                 '/truss_plant:\n  ros__parameters: {xi: 0.05}\n')
    tree = load_parameter_file(str(f))
    assert node_parameters(tree, 'truss_plant') == {'omega': 0.5, 'xi': 0.05}
    assert node_parameters(tree, 'fuzzy_fl_controller') == {'omega': 0.5, 'xi': 0.1}


def test_overrides_parse_values_as_yaml():
    tree = apply_overrides({}, ['fuzzy_fl_controller.lambda=0.8',
                                'truss_plant.initial_state=[0.1, 0.0]',
                                "fuzzy_fl_controller.mode='off'", '/**.omega=0.4'])
    assert tree['fuzzy_fl_controller'] == {'lambda': 0.8, 'mode': 'off'}
    assert tree['truss_plant'] == {'initial_state': [0.1, 0.0]}
    assert node_parameters(tree, 'truss_plant')['omega'] == 0.4


@pytest.mark.parametrize('bad', ['lambda=0.8', 'fuzzy_fl_controller.lambda', '.x=1'])
def test_malformed_override_is_rejected(bad):
    with pytest.raises(ParameterFileError, match='NODE.PARAM=VALUE'):
        apply_overrides({}, [bad])


def test_bad_files_are_rejected_with_the_reason(tmp_path):
    with pytest.raises(ParameterFileError, match='cannot read'):
        load_parameter_file(str(tmp_path / 'missing.yaml'))
    f = tmp_path / 'bad.yaml'
    f.write_text('truss_plant: {gamma: 0.1}\n')
    with pytest.raises(ParameterFileError, match="'truss_plant' has no 'ros__parameters'"):
        load_parameter_file(str(f))
    f.write_text('truss_plant: [\n')
    with pytest.raises(ParameterFileError, match='not valid YAML'):
        load_parameter_file(str(f))


def test_rendered_yaml_reads_back():
    text = to_parameter_yaml({'truss_plant': {'gamma': 0.02, 'initial_state': [0.3, 0.0]}})
    assert parse_parameter_tree(yaml.safe_load(text)) == {
        'truss_plant': {'gamma': 0.02, 'initial_state': [0.3, 0.0]}}
