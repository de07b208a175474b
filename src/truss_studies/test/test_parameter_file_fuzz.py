"""Garbage in parameter files: load_scenario and the commands end in a clear error, never a crash.

Hypothesis writes random YAML trees, wrong types, NaN, huge numbers and arrays and deep
nesting into a parameter file and hands it to :func:`truss_studies.scenario.load_scenario`
(what scripts/simulate, compare, sweep and recheck call) and to the commands' ``main``.
Every outcome is a scenario or a ParameterFileError naming the file (or the node) or a
ParameterError naming the parameter; any other exception fails the test. The examples are
derandomized (the same every run, no example database), so that CI is reproducible.
"""

import math
import os
from pathlib import Path
import re

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import pytest
import yaml

from fuzzy_fl_controller.parameters import CONTROLLER_NODE, controller_node_params
from truss_plant.parameters import DRIVER_NODE_PARAMS, PLANT_NODE, PLANT_NODE_PARAMS
from truss_runtime.param_files import ParameterFileError, load_parameter_file, to_parameter_yaml
from truss_runtime.params import DOUBLE, DOUBLE_ARRAY, INTEGER, ParameterError
from truss_studies.scenario import configs_from_tree, load_scenario
from truss_studies.tools import simulate

PAPER = Path(__file__).resolve().parents[3] / 'config' / 'paper.yaml'
SPECS = [(PLANT_NODE, s) for s in PLANT_NODE_PARAMS] + \
    [(CONTROLLER_NODE, s) for s in controller_node_params()]
NAMES = sorted({s.name for _, s in SPECS})
# the same examples on every run (no database): a failure in CI is a failure here
FUZZ = settings(derandomize=True, database=None, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])

numbers = st.one_of(st.floats(), st.integers(-2**70, 2**70), st.sampled_from(
    [math.nan, math.inf, -math.inf, 0, -1, 1e308, 2**63, -2**63 - 1, 10**400]))
scalars = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=6),
                    st.sampled_from(['off', '1e6', '.nan', '2001-12-14', '0x1f', '~', '']))
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(
    st.one_of(st.text(max_size=4), st.integers()), inner, max_size=3), max_leaves=10)
node_names = st.sampled_from(['/**', PLANT_NODE, f'/{CONTROLLER_NODE}', '/rig_a/truss_plant',
                              '/**/fuzzy_fl_controller', 'other_node', '/a/*', ''])
parameter_maps = st.dictionaries(st.one_of(st.sampled_from(NAMES), st.text(max_size=4),
                                           st.integers()), values, max_size=4)
trees = st.one_of(values, st.dictionaries(
    st.one_of(node_names, st.integers()),
    st.one_of(values, st.fixed_dictionaries({'ros__parameters': st.one_of(parameter_maps,
                                                                          values)})),
    max_size=3))


def _write(tmp_path, text, name='params.yaml') -> str:
    path = tmp_path / name
    path.write_text(text, encoding='utf-8', errors='surrogateescape')
    return str(path)


def _names_in(tree) -> set:
    """Every node and parameter name a tree holds, as text."""
    names = set()
    if isinstance(tree, dict):
        for node, entry in tree.items():
            names.add(str(node).rstrip('/*').split('/')[-1] or str(node))
            params = entry.get('ros__parameters') if isinstance(entry, dict) else None
            if isinstance(params, dict):
                names.update(str(p) for p in params)
    return names


def assert_clear(exc: Exception, path: str, names: set) -> None:
    """Assert that ``exc`` is one of the project's two errors and names what is wrong."""
    text = str(exc)
    assert isinstance(exc, (ParameterError, ParameterFileError)), repr(exc)
    assert len(text) < 2000, f'a message of {len(text)} characters'
    named = any(f"'{n}'" in text or (n and re.search(rf'(?<!\w){re.escape(n)}(?!\w)', text))
                for n in names)
    if isinstance(exc, ParameterError):
        assert f"parameter '{exc.name}'" in text and named, (names, text)
    else:
        assert path in text or named, (names, text)


def _load(path: str, names: set):
    try:
        return load_scenario(path, [])
    except Exception as exc:  # noqa: BLE001 - the test checks every exception's type
        assert_clear(exc, path, names)
        return None


@settings(FUZZ, max_examples=60)
@given(tree=trees)
def test_a_random_yaml_tree_is_a_scenario_or_a_clear_error(tree, tmp_path):
    path = _write(tmp_path, yaml.safe_dump(tree, allow_unicode=True))
    _load(path, _names_in(tree))


@settings(FUZZ, max_examples=80)
@given(which=st.sampled_from(SPECS), value=values, wildcard=st.booleans())
def test_one_wrong_value_in_the_paper_case_is_an_error_naming_it(which, value, wildcard,
                                                                  tmp_path):
    node, spec = which
    tree = load_parameter_file(str(PAPER))
    if wildcard:                  # for both nodes: neither entry may set it too
        for params in tree.values():
            params.pop(spec.name, None)
    tree.setdefault('/**' if wildcard else node, {})[spec.name] = value
    path = _write(tmp_path, to_parameter_yaml(tree))
    result = _load(path, {spec.name})
    if result is not None:            # accepted: then it is a value of the spec
        spec.coerce(value)


@settings(FUZZ, max_examples=40)
@given(text=st.one_of(st.text(max_size=200), st.binary(max_size=200).map(
    lambda b: b.decode('utf-8', 'surrogateescape'))))
def test_garbage_text_is_a_scenario_or_a_clear_error(text, tmp_path):
    path = _write(tmp_path, text)
    _load(path, set())


MAPS = ('{a: 1.0}', '{0.5: 1, 0.25: 2}')


def test_nan_infinity_huge_numbers_maps_and_huge_arrays_name_the_parameter(tmp_path):
    huge_array = '[' + ', '.join(['0.5'] * 10_000) + ']'
    for node, spec in SPECS:
        if spec.type not in (DOUBLE, INTEGER, DOUBLE_ARRAY):
            continue
        bad = ['.nan', '.inf', '-.inf', '1' + '0' * 400, *MAPS, '!!set {0.5}', 'x', 'true',
               '[[1.0]]', '~']
        bad += [huge_array, '[.nan]', '[1e400]', '[true]'] if spec.type == DOUBLE_ARRAY else []
        bad += ['9223372036854775808', '1.5'] if spec.type == INTEGER else []
        for text in bad:
            path = _write(tmp_path, f'{node}:\n  ros__parameters:\n    {spec.name}: {text}\n')
            with pytest.raises(ParameterError) as raised:
                load_scenario(path, [])
            # a map (a set is one) holds sub-parameters, as rcl reads it: theta: {a: 1} is
            # theta.a, which is no parameter
            expected = spec.name + '.' if text in MAPS else spec.name
            assert (raised.value.name.startswith(expected) if text in MAPS
                    else raised.value.name == expected), (text[:40], str(raised.value))
            assert len(str(raised.value)) < 1000         # a huge value is shortened
    path = _write(tmp_path, f'{PLANT_NODE}:\n  ros__parameters:\n    noise_seed: {2**63}\n')
    with pytest.raises(ParameterError, match="'noise_seed'.* has 64 bits"):   # no maximum
        configs_from_tree(load_parameter_file(path), DRIVER_NODE_PARAMS)      # (a driver's)


@pytest.mark.parametrize('override, name', [
    (f'{PLANT_NODE}.control_rate_factor=100.0', 'control_rate_factor'),   # the nodes differ
    (f'{PLANT_NODE}.omega=0.4', 'omega'),
    (f'{PLANT_NODE}.plant_rate_factor=999.0', 'control_rate_factor'),     # no whole ratio
    ('/**.control_rate_factor=1e-300', 'control_rate_factor'),            # an infinite one
])
def test_plant_and_controller_that_do_not_fit_are_parameter_errors(override, name):
    with pytest.raises(ParameterError) as raised:
        load_scenario(str(PAPER), [override, f'{PLANT_NODE}.plant_rate_factor=1e308']
                      if override.startswith('/**') else [override])
    assert raised.value.name == name, str(raised.value)


def test_deep_nesting_and_a_number_as_name_are_clear_errors(tmp_path):
    deep = _write(tmp_path, f'{PLANT_NODE}:\n  ros__parameters:\n    gamma: '
                  + '[' * 100_000 + ']' * 100_000 + '\n')
    with pytest.raises(ParameterFileError, match='nested too deeply|nesting depth') as raised:
        load_scenario(deep, [])
    assert deep in str(raised.value)
    with pytest.raises(ParameterFileError, match='nested too deeply|nesting depth') as raised:
        load_scenario(None, [f'{PLANT_NODE}.gamma=' + '[' * 100_000])
    assert len(str(raised.value)) < 1000           # the item is shortened
    number = _write(tmp_path, f'{PLANT_NODE}:\n  ros__parameters:\n    7: 1.0\n    z: 2.0\n')
    with pytest.raises(ParameterError, match="parameter '7' = 1.0 is invalid: not a parameter"):
        load_scenario(number, [])


@settings(FUZZ, max_examples=8)
@given(tree=trees, override=st.text(max_size=30))
def test_simulate_exits_0_or_2_with_one_error_line(tree, override, tmp_path, capsys):
    """Check scripts/simulate on a random file and a random --set: exit 0, or 2 and one line."""
    path = _write(tmp_path, yaml.safe_dump(tree, allow_unicode=True))
    out = tmp_path / 'out'
    code = simulate.main(['--params', path, f'--set={override}', '--periods', '0.001',
                          '--out', str(out)])
    err = capsys.readouterr().err
    assert code in (0, 2), code
    if code == 2:
        assert err.startswith('simulate: error: ') and 'Traceback' not in err, err
    else:
        assert os.path.isfile(out / 'metrics.json')
