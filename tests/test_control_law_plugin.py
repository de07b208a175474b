"""Control-law plugins: the example installed as a user installs it, through every tool.

examples/truss_law_example (the law ``pd_example``) and the bad plugins of tests/plugins are
installed with pip, offline, each into a directory of its own (tests/plugin_install.py; never
into the venv), once per module and only when a test asks for it. A test puts one on
PYTHONPATH for the processes it starts and on ``sys.path`` for the commands it calls here; the
registry's cache is cleared before and after, so no other test sees the plugin.
"""

import json
import math
import os
from pathlib import Path
import re

import numpy as np
from plugin_install import install_plugin
import pytest

from conftest import PAPER_YAML, ROOT, run_experiment, wait_for
from fuzzy_fl_controller.core import batch
from fuzzy_fl_controller.core.closed_loop import simulate
from fuzzy_fl_controller.core.controller import ControllerConfig, law_names
from fuzzy_fl_controller.core.laws import PluginError, registry
from truss_recording.parts import open_mcap
from truss_runtime.params import ParameterError
from truss_studies.run_log import read_run
from truss_studies.scenario import load_scenario

EXAMPLE = Path(ROOT, 'examples', 'truss_law_example')
PLUGINS = {'example': EXAMPLE, **{name: Path(ROOT, 'tests', 'plugins', name)
                                  for name in ('broken_law', 'nan_law', 'not_a_law')}}
PD = ["fuzzy_fl_controller.mode='pd_example'", 'fuzzy_fl_controller.pd_example.kp=0.5']
NAN = ["fuzzy_fl_controller.mode='nan_law'"]
STATUS_TOPIC = '/truss/controller_status'
BROKEN = ("control law plugin 'broken_law' (entry point broken_law:Law of "
          'truss-test-broken-law) failed to import: RuntimeError: broken_law needs a module '
          'this machine lacks (raised on purpose)')


@pytest.fixture(scope='module')
def installed(tmp_path_factory):
    """Return ``target(name)``: the directory plugin ``name`` is installed in (on first use)."""
    targets = {}

    def target(name):
        if name not in targets:
            base = tmp_path_factory.mktemp(f'plugin_{name}')
            targets[name] = str(install_plugin(PLUGINS[name], base / 'site'))
        return targets[name]
    return target


@pytest.fixture
def plugin(installed, monkeypatch):
    """Return ``use(name)``: put plugin ``name`` on PYTHONPATH and sys.path for this test."""
    def use(name):
        target = installed(name)
        monkeypatch.setenv('PYTHONPATH', os.pathsep.join(
            [target] + [p for p in [os.environ.get('PYTHONPATH')] if p]))
        monkeypatch.syspath_prepend(target)
        registry.registered.cache_clear()
        return target
    yield use
    registry.registered.cache_clear()      # before monkeypatch takes the path back


@pytest.fixture(scope='module')
def recorded(installed, tmp_path_factory):
    """Record one lockstep forcing period of each of pd_example and nan_law: {law: out dir}."""
    runs = {}
    for law, overrides in (('pd_example', PD), ('nan_law', NAN)):
        out = tmp_path_factory.mktemp(f'run_{law}')
        target = installed('example' if law == 'pd_example' else law)
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv('PYTHONPATH', target + os.pathsep + os.environ.get('PYTHONPATH', ''))
            result = run_experiment(out, periods=1, timeout=120, overrides=overrides, wait=180)
        assert result.returncode == 0, result.stderr
        runs[law] = out
    return runs


def _statuses(path):
    """Return the recorded ControllerStatus messages, in order."""
    return [msg for _, _, msg in open_mcap(str(path)).decoded_messages([STATUS_TOPIC])]


def _one_error_line(err, command):
    """Check that ``err`` is one line, ``COMMAND: error: ...``; return the message."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f'{command}: error: '), err
    return lines[0][len(f'{command}: error: '):]


# ------------------------------------------------------------------ the example and its docs
def test_the_docs_show_the_example_as_it_is():
    doc = Path(ROOT, 'docs', 'control_laws.md').read_text(encoding='utf-8')
    section = doc[doc.index('## Writing a law'):]
    blocks = re.findall(r'```(\w+)\n(.*?)```', section, re.S)
    assert blocks[0] == ('python', (EXAMPLE / 'truss_law_example.py').read_text())
    toml = (EXAMPLE / 'pyproject.toml').read_text()
    assert blocks[1][0] == 'toml' and blocks[1][1] in toml
    assert 'ros2 run fuzzy_fl_controller controller_node --ros-args -p mode:=pd_example ' \
        '-p pd_example.kp:=0.5' in blocks[2][1]
    for folder in ('examples', 'tests/plugins'):          # not packages of the colcon build
        assert Path(ROOT, folder, 'COLCON_IGNORE').is_file(), folder


def test_the_example_installs_beside_the_venv_and_registers_pd_example(plugin):
    from importlib import metadata
    target = plugin('example')
    assert law_names()[-1] == 'pd_example'
    law = registry.law_class('pd_example')
    assert law.__module__ == 'truss_law_example' and law.KERNEL is None
    assert law.TERMS == ('proportional', 'derivative')
    dist = metadata.distribution('truss-law-example')
    assert str(dist.locate_file('')) == target             # not in the venv
    assert [(e.group, e.value) for e in dist.entry_points] == [
        (registry.ENTRY_POINT_GROUP, 'truss_law_example:PDExample')]
    with pytest.raises(ParameterError, match=r"^parameter 'pd_example.kp' = -0.5 is invalid: "
                       'a finite double, >= 0$'):
        ControllerConfig.from_dict({'mode': 'pd_example', 'pd_example.kp': -0.5})


# ------------------------------------------------------------------ the example, everywhere
def test_pd_example_over_ros_is_the_offline_loop_to_the_bit(recorded, plugin):
    plugin('example')
    path = recorded['pd_example'] / 'run.mcap'
    traj = read_run(str(path)).trajectory()
    plant, controller, _ = load_scenario(PAPER_YAML, PD)
    ref = simulate(plant, controller, 1)
    assert len(traj.x) == 2000 and ref.safe_commands == 0
    for name in ('x', 'x_dot', 'force'):
        assert np.array_equal(getattr(traj, name), getattr(ref, name)), name
    statuses = _statuses(path)
    assert len(statuses) >= 400 and {s.mode for s in statuses} == {'pd_example'}
    assert {tuple(s.term_names) for s in statuses} == {('proportional', 'derivative')}
    assert all(s.fault == '' and s.force_unsaturated == sum(s.terms) for s in statuses)
    kp = controller.config.law_params()['kp']
    assert kp == 0.5 and all(s.terms[0] == -kp * s.error for s in statuses)


def test_recheck_and_analyze_read_the_pd_example_recording(recorded, plugin, tmp_path, capsys):
    from truss_studies.tools import analyze, recheck
    plugin('example')
    out = recorded['pd_example']
    assert recheck.main([str(out / 'run.mcap')]) == 0
    report = capsys.readouterr().out
    assert '(mode pd_example, lockstep)' in report and 'first divergence: none' in report
    assert analyze.main([str(out / 'run.mcap'), '--out', str(tmp_path)]) == 0
    assert '| pd_example | pd_example | lockstep | 2000 |' in capsys.readouterr().out
    analyzed = json.loads((tmp_path / 'pd_example' / 'metrics.json').read_text())
    run = json.loads((out / 'metrics.json').read_text())          # of run_experiment
    assert {k: analyzed[k] for k in run} == run and 'theorem_holds' in analyzed


def test_the_batch_engine_runs_pd_example_scenario_by_scenario(plugin):
    plugin('example')
    plant, controller, _ = load_scenario(PAPER_YAML, PD)
    plants = batch.PlantBatch.from_config(plant, size=3, alpha3=[1.0e4, 1.15e4, 1.3e4])
    ctls = batch.ControllerBatch.from_config(controller.config, mode=['pd_example', 'fl',
                                                                      'pd_example'])
    assert batch.kernel_codes(ctls).tolist() == [-1, 1, -1]        # -1: the fallback
    result = batch.simulate_batch(plants, ctls, 1)
    for i in (0, 2):
        assert result.row(i) == batch.scalar_reference(plants, ctls, i, 1)
    assert result.metrics['rms_error'][0] != result.metrics['rms_error'][2]


def test_a_sweep_runs_pd_example_on_its_workers(plugin, tmp_path):
    import subprocess
    import sys
    plugin('example')                                     # the workers inherit PYTHONPATH
    out = tmp_path / 'mc'
    proc = subprocess.run(
        [sys.executable, '-m', 'truss_studies.tools.sweep', 'montecarlo', '--modes',
         'pd_example', 'fl', '--scenarios', '2', '--periods', '1', '--workers', '1',
         '--check', '4', '--quiet', '--set', PD[1], '--out', str(out)],
        capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['runs'] == 4 and set(summary['per_mode']) == {'pd_example', 'fl'}
    assert summary['check']['max_abs_deviation_all'] <= 1e-9
    assert (out / 'montecarlo.csv').read_text().count(',pd_example,') == 2


# ------------------------------------------------------------------ plugins that cannot be used
def test_a_plugin_that_raises_at_import_stops_the_node_with_one_line(plugin, node_processes):
    plugin('broken_law')
    node = node_processes('fuzzy_fl_controller', 'controller_node')
    node.expected_exit_code = 2
    wait_for(lambda: node.poll() is not None, 30, 'controller_node exits')
    log = node.log_tail()
    assert node.poll() == 2 and 'Traceback' not in log, log
    assert f'cannot start: {BROKEN}' in log


@pytest.mark.parametrize('command, args', [
    ('run_experiment', ['--periods', '1', '--out', '{out}']),
    ('simulate', ['--periods', '1', '--out', '{out}']),
    ('sweep', ['montecarlo', '--scenarios', '2', '--out', '{out}']),
    ('sweep', ['bifurcation', '--points', '2', '--out', '{out}']),
    ('compare', ['--periods', '1', '--out', '{out}']),
    ('demo', ['--periods', '1', '--runs-dir', '{out}']),
    ('recheck', [str(Path(ROOT, 'tests', 'data', 'paper_1period.mcap')), '--json', '{out}']),
])
def test_a_plugin_that_raises_at_import_stops_every_command_before_it_starts(
        plugin, tmp_path, capsys, command, args):
    import importlib
    plugin('broken_law')
    module = importlib.import_module({'run_experiment': 'truss_bringup.tools.run_experiment',
                                      'demo': 'truss_bringup.demo'}.get(
                                          command, f'truss_studies.tools.{command}'))
    out = tmp_path / 'out'
    try:
        code = module.main([a.replace('{out}', str(out)) for a in args])
    except SystemExit as exc:          # argparse's exit: --modes, while the parser is built
        code = exc.code
    assert code == 2
    assert _one_error_line(capsys.readouterr().err, command) == BROKEN
    assert not out.exists()                     # no outputs, no run directory, no process


def test_a_class_that_is_not_a_control_law_is_refused_naming_it(plugin, capsys):
    from truss_studies.tools import simulate as tool
    plugin('not_a_law')
    with pytest.raises(PluginError, match=r"^control law 'not_a_law' \(entry point "
                       r"not_a_law:Law of truss-test-not-a-law\): <class 'not_a_law.Law'> is "
                       'not a subclass of fuzzy_fl_controller.core.laws.ControlLaw$'):
        law_names()
    assert tool.main(['--periods', '1', '--out', 'unused']) == 2
    assert 'is not a subclass of' in _one_error_line(capsys.readouterr().err, 'simulate')


@pytest.mark.parametrize('arg', ['mode:=nope', 'pd_example.kp:=-0.5'])
def test_the_node_refuses_an_unknown_law_and_a_bad_gain_at_start(plugin, node_processes, arg):
    plugin('example')
    refusal = {'mode:=nope': "parameter 'mode' = 'nope' is invalid: one of "
                             + ', '.join(repr(n) for n in law_names()),     # the plugin too
               'pd_example.kp:=-0.5': "parameter 'pd_example.kp' = -0.5 is invalid: a finite "
                                      'double, >= 0'}[arg]
    node = node_processes('fuzzy_fl_controller', 'controller_node', '-p', arg)
    node.expected_exit_code = 2
    wait_for(lambda: node.poll() is not None, 30, 'controller_node exits')
    log = node.log_tail()
    assert node.poll() == 2 and f'cannot start: {refusal}\n' in log + '\n', log
    assert "'pd_example'" in refusal or arg.startswith('pd_example')


def test_run_experiment_refuses_an_unknown_law_listing_the_registered_ones(plugin, tmp_path,
                                                                           capsys):
    from truss_bringup.tools import run_experiment as tool
    plugin('example')
    out = tmp_path / 'out'
    assert tool.main(['--set', 'fuzzy_fl_controller.mode=nope', '--periods', '1',
                      '--out', str(out)]) == 2
    message = _one_error_line(capsys.readouterr().err, 'run_experiment')
    names = ', '.join(repr(n) for n in law_names())
    assert message.endswith(f"parameter 'mode' = 'nope' is invalid: one of {names}"), message
    assert 'pd_example' in names and not out.exists()


# ------------------------------------------------------------------ a law whose force is NaN/inf
def test_a_non_finite_force_gets_the_safe_command_over_ros_and_offline(recorded, plugin,
                                                                       tmp_path, capsys):
    from truss_studies.tools import recheck
    from truss_studies.tools import simulate as tool
    plugin('nan_law')
    path = recorded['nan_law'] / 'run.mcap'
    statuses = _statuses(path)
    assert len(statuses) >= 400 and {s.mode for s in statuses} == {'nan_law'}
    assert {(s.force, s.fault) for s in statuses} == {(0.0, 'force_non_finite')}
    traj = read_run(str(path)).trajectory()
    plant, controller, _ = load_scenario(PAPER_YAML, NAN)
    ref = simulate(plant, controller, 1)
    assert ref.safe_commands == 400 and ref.diverged_tau is None and not ref.force.any()
    for name in ('x', 'x_dot', 'force'):
        assert np.array_equal(getattr(traj, name), getattr(ref, name)), name
    assert recheck.main([str(path)]) == 0 and 'first divergence: none' in capsys.readouterr().out
    assert tool.main(['--set', NAN[0], '--periods', '1', '--out', str(tmp_path)]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)['max_abs_force'] == 0.0 and 'Traceback' not in out.err
    assert '400 control samples got the safe command' in out.err
    assert math.isfinite(json.loads(out.out)['max_abs_error'])
