"""The one description of an experiment, and the two that start it: runner and launch file.

The description (truss_bringup.experiment) is checked as data, its node arguments as rcl
reads them, and the launch file by its syntax tree (``launch`` is not on PyPI, so it is
never imported here): it declares no node, parameter or argument of its own. A namespaced
run_experiment puts every node, the recorder included, in the namespace.
"""

import ast
import json
import os
from pathlib import Path

import numpy as np
import pytest

from conftest import PAPER_YAML, ROOT, run_experiment
from fuzzy_fl_controller.core.closed_loop import simulate
from truss_bringup import experiment as ex
from truss_bringup.tools.run_experiment import (
    command,
    live_access,
    parser,
    split_ros_arguments,
)
from truss_runtime import param_files
from truss_studies.scenario import configs_from_tree, load_scenario

LAUNCH_FILE = Path(ROOT, 'src', 'truss_bringup', 'launch', 'experiment.launch.py')
NODES = [('mcap_recorder', 'truss_recording', 'recorder_node', False),
         ('fuzzy_fl_controller', 'fuzzy_fl_controller', 'controller_node', True),
         ('truss_plant', 'truss_plant', 'plant_node', True)]


def _layout(experiment):
    return [(p.name, p.package, p.executable, p.lifecycle) for p in experiment.processes]


# ------------------------------------------------------------------------ the description
def test_a_run_is_recorder_controller_and_plant_with_the_runners_parameters(tmp_path):
    out = str(tmp_path)
    run = ex.describe(out, PAPER_YAML, ["fuzzy_fl_controller.mode='fl'"], 'lockstep', 2)
    assert _layout(run) == NODES
    assert run.final_process == 'truss_plant' and run.processes[-1].name == 'truss_plant'
    params = os.path.join(out, 'parameters.yaml')
    assert run.parameters_file == params and run.recording == os.path.join(out, 'run.mcap')
    assert (run.steps, run.commands) == (4000, 800)        # 2 periods, decimation 5
    for p in run.processes:
        assert p.namespace == '/' and p.remappings == ()
        assert p.status_file == os.path.join(out, f'{p.name}.status.json')
        assert p.parameters['status_file'] == p.status_file
    recorder, controller, plant = run.processes
    assert dict(recorder.parameters) == {
        'output': run.recording, 'run_parameters_file': params, 'last_step': 3999,
        'run_metadata': ['time_mode=lockstep', 'periods=2.0',
                         f'git_revision={ex.git_revision()}'],
        'status_file': recorder.status_file}
    assert recorder.parameter_files == ()
    for node in (controller, plant):
        assert node.parameter_files == (params,)
        assert dict(node.parameters) == {'status_file': node.status_file}
    assert run.tree['/**']['time_mode'] == 'lockstep'
    assert run.tree['truss_plant']['periods'] == 2.0
    assert run.tree['truss_plant']['shutdown_when_done'] is True
    assert run.tree['truss_plant']['expected_subscribers'] == 2      # controller, recorder
    assert run.tree['fuzzy_fl_controller']['expected_subscribers'] == 2   # plant, recorder
    assert run.tree['fuzzy_fl_controller']['mode'] == 'fl'
    assert run.controller.config.mode == 'fl'
    assert 'autostart' not in run.tree['truss_plant']     # the nodes' default: true


def test_a_live_run_adds_the_bridge_and_a_reader_of_each_topic(tmp_path):
    run = ex.describe(str(tmp_path), PAPER_YAML, (), 'realtime', 1, 'driver_node',
                      live_port=0)
    assert _layout(run) == [('live_bridge', 'truss_live', 'live_bridge', False)] + \
        NODES[:2] + [('truss_plant', 'truss_plant', 'driver_node', True)]
    bridge = run.process('live_bridge')
    assert bridge.parameters['port'] == 0
    assert bridge.parameters['parameter_nodes'] == ['/fuzzy_fl_controller']
    assert {k: bridge.parameters[k] for k in ex.LIVE_ACCESS} == {
        'address': '127.0.0.1', 'allow_remote': False, 'allow_parameter_writes': False}
    assert run.tree['truss_plant']['expected_subscribers'] == 3
    assert run.tree['fuzzy_fl_controller']['expected_subscribers'] == 3
    assert run.tree['/**']['time_mode'] == 'realtime'


def test_the_live_views_access_is_given_to_the_bridge_and_checked_as_it_checks_it(tmp_path):
    run = ex.describe(str(tmp_path), PAPER_YAML, (), 'lockstep', 1, live_port=0,
                      live_access={'address': '0.0.0.0', 'allow_remote': True,
                                   'allow_parameter_writes': True})
    assert {k: run.process('live_bridge').parameters[k] for k in ex.LIVE_ACCESS} == {
        'address': '0.0.0.0', 'allow_remote': True, 'allow_parameter_writes': True}
    for access, message in (({'address': '0.0.0.0'}, "'0.0.0.0' is not a loopback address"),
                            ({'allow_remote': 'yes'}, "parameter 'allow_remote' = 'yes'"),
                            ({'port': 1}, 'live view option port: expected one of address')):
        with pytest.raises(ValueError, match=message):
            ex.describe(str(tmp_path), PAPER_YAML, (), 'lockstep', 1, live_port=0,
                        live_access=access)
    with pytest.raises(ValueError, match='allow_parameter_writes need a live view'):
        ex.describe(str(tmp_path), PAPER_YAML, (), 'lockstep', 1,
                    live_access={'allow_parameter_writes': True})


def test_a_namespaced_run_has_every_node_there_and_a_file_that_matches_them(tmp_path):
    run = ex.describe(str(tmp_path), PAPER_YAML, ['truss_plant.gamma=0.03'], 'lockstep', 1,
                      live_port=8765, namespace='rig_a/')
    assert run.namespace == '/rig_a'
    assert {p.namespace for p in run.processes} == {'/rig_a'}
    assert run.process('truss_plant').fully_qualified_name == '/rig_a/truss_plant'
    assert run.process('live_bridge').parameters['parameter_nodes'] == \
        ['/rig_a/fuzzy_fl_controller']
    assert run.process('mcap_recorder').ros_arguments()[:2] == ['-r', '__ns:=/rig_a']
    written = param_files.read_yaml(run.parameters_yaml)
    assert list(written) == ['/**', '/rig_a/truss_plant', '/rig_a/fuzzy_fl_controller']
    # read back as the tools read a recording's run_parameters: the same tree, the same run
    tree = param_files.parse_parameter_tree(written)
    assert tree == run.tree
    plant, controller = configs_from_tree(tree)
    assert plant.as_dict()['gamma'] == 0.03 and plant.as_dict() == run.plant.as_dict()


def test_a_parameter_file_describes_one_pair_in_any_namespace():
    tree = param_files.parse_parameter_tree({
        '/**': {'ros__parameters': {'omega': 0.5}},
        '/**/truss_plant': {'ros__parameters': {'gamma': 0.03}},
        '/rig_a/truss_plant': {'ros__parameters': {'xi': 0.04}},
        'rig_a/fuzzy_fl_controller': {'ros__parameters': {'mode': 'fl'}}})
    assert tree == {'/**': {'omega': 0.5}, 'truss_plant': {'gamma': 0.03, 'xi': 0.04},
                    'fuzzy_fl_controller': {'mode': 'fl'}}
    assert param_files.in_namespace(tree, '/') == tree
    with pytest.raises(param_files.ParameterFileError, match="node 'truss_plant' in "
                       "namespaces '/rig_a' and '/rig_b'"):
        param_files.parse_parameter_tree({
            '/rig_a/truss_plant': {'ros__parameters': {'gamma': 0.03}},
            '/rig_b/truss_plant': {'ros__parameters': {'gamma': 0.01}}})


@pytest.mark.parametrize('namespace', ['/', '/rig_a'])
def test_rcl_gives_each_node_the_parameters_of_the_description(tmp_path, namespace):
    """Give each node, through rcl, exactly the parameters the description says.

    The arguments of each process are parsed by rcl as the node's own would be: the file's
    entries match the node in its namespace, the -p values keep their types.
    """
    import rclpy
    run = ex.describe(str(tmp_path), PAPER_YAML, ['truss_plant.gamma=0.03'], 'lockstep', 2,
                      live_port=0, namespace=namespace)
    ex.prepare(run)
    for process in run.processes:
        context = rclpy.Context()
        rclpy.init(args=['node', '--ros-args', *process.ros_arguments()], context=context)
        try:
            node = rclpy.create_node(process.name, context=context,
                                     automatically_declare_parameters_from_overrides=True)
            assert node.get_fully_qualified_name() == process.fully_qualified_name
            expected = dict(param_files.node_parameters(run.tree, process.name)
                            if process.parameter_files else {}, **process.parameters)
            got = {name: node.get_parameter(name).value for name in expected}
            assert got == {k: list(v) if isinstance(v, tuple) else v
                           for k, v in expected.items()}, process.name
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
    assert run.process('truss_plant').parameter_files == (run.parameters_file,)


def test_ros_values_survive_quoting():
    assert ex.ros_value("it's") == "'it''s'"
    assert ex.ros_value(['a=1', 'b']) == "['a=1','b']"
    assert ex.ros_value(True) == 'true' and ex.ros_value(-1) == '-1'
    assert ex.ros_value(2.0) == '2.0'


@pytest.mark.parametrize('kwargs, message', [
    ({'namespace': '/rig a'}, 'not a ROS namespace'),
    ({'namespace': '/1rig'}, 'not a ROS namespace'),
    ({'plant': 'nope'}, "plant executable 'nope'"),
    ({'time_mode': 'fast'}, "time mode 'fast'"),
    ({'periods': -1.0}, 'periods = -1.0'),
    ({'overrides': ['truss_plant.plant_rate_factor=999.0']}, '999 / 200'),
    ({'overrides': ['nobody.x=1']}, "unknown node 'nobody'"),
])
def test_a_run_that_cannot_be_is_refused_with_the_reason(tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=message):
        ex.describe(str(tmp_path), PAPER_YAML, **{'periods': 1.0, **kwargs})


def test_prepare_writes_the_parameter_file_and_never_touches_a_finished_run(tmp_path):
    run = ex.describe(str(tmp_path / 'run'), PAPER_YAML, (), 'lockstep', 1)
    ex.prepare(run)
    assert Path(run.parameters_file).read_text() == run.parameters_yaml
    stale = Path(run.process('truss_plant').status_file)
    stale.write_text('{"fault": "an earlier attempt"}')
    ex.prepare(run)
    assert not stale.exists(), 'a status file of an earlier attempt was left'
    Path(run.recording).write_bytes(b'a run')
    Path(run.parameters_file).write_text('the run\'s own')
    with pytest.raises(FileExistsError, match='run.mcap exists'):
        ex.prepare(run)
    assert Path(run.parameters_file).read_text() == 'the run\'s own'


def test_exit_reasons_name_the_process_and_its_fault(tmp_path):
    run = ex.describe(str(tmp_path), PAPER_YAML, (), 'lockstep', 1)
    assert run.exit_reason('truss_plant', 0) == 'truss_plant exited with code 0: the run is over'
    assert run.exit_reason('mcap_recorder', 2) == 'mcap_recorder exited early with code 2'
    Path(run.process('truss_plant').status_file).write_text(json.dumps(
        {'lifecycle_state': 'unconfigured', 'fault': 'stepping thread died: OSError: bus'}))
    assert run.exit_reason('truss_plant', 1) == \
        'truss_plant exited with code 1: stepping thread died: OSError: bus'
    refused = {'lifecycle_state': 'unconfigured', 'fault': None, 'refusal': 'bad gains'}
    assert ex.exit_report('fuzzy_fl_controller', 2, refused, early=True) == \
        'fuzzy_fl_controller exited early with code 2: bad gains'
    assert ex.exit_report('fuzzy_fl_controller', -2, dict(refused, lifecycle_state='active')) \
        == 'fuzzy_fl_controller exited with code -2'


def test_the_launch_arguments_describe_the_same_run(tmp_path):
    defaults = {name: default for name, default, _ in ex.launch_arguments()}
    assert set(defaults) == {'params_file', 'time_mode', 'periods', 'output', 'plant',
                             'autostart', 'namespace', 'live', 'live_address', 'allow_remote',
                             'allow_parameter_writes'}
    assert os.path.basename(defaults['params_file']) == 'paper.yaml'
    run = ex.describe_launch(defaults)
    assert _layout(run) == NODES and run.namespace == '/'
    assert run.recording == os.path.join('.', 'run.mcap')
    assert (run.steps, run.process('mcap_recorder').parameters['last_step']) == (0, -1)
    assert run.tree['truss_plant']['shutdown_when_done'] is False      # periods:=0: no end
    args = dict(defaults, output=str(tmp_path / 'x.mcap'), periods='2', namespace='rig_a',
                autostart='false', live='8765', time_mode='realtime',
                allow_parameter_writes='true')
    launched = ex.describe_launch(args)
    direct = ex.describe(str(tmp_path), defaults['params_file'], (), 'realtime', 2.0,
                         live_port=8765, namespace='/rig_a', autostart=False,
                         recording='x.mcap', live_access={'allow_parameter_writes': True})
    assert launched.processes == direct.processes
    assert launched.parameters_yaml == direct.parameters_yaml
    assert launched.tree['truss_plant']['autostart'] is False
    with pytest.raises(ValueError, match='autostart:=maybe'):
        ex.describe_launch(dict(defaults, autostart='maybe'))
    with pytest.raises(ValueError, match="allow_remote: the live view's options need live"):
        ex.describe_launch(dict(defaults, allow_remote='true'))


# ------------------------------------------------------------------------ the launch file
def _calls(tree, name):
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and isinstance(n.func, ast.Name) and n.func.id == name]


def _function(tree, name):
    return next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == name)


def _string_constants(tree):
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, (ast.Module, ast.FunctionDef)) and n.body
                  and isinstance(n.body[0], ast.Expr)
                  and isinstance(n.body[0].value, ast.Constant)}
    return {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
            and isinstance(n.value, str) and id(n) not in docstrings}


def test_the_launch_file_maps_the_description_and_adds_no_node_of_its_own(tmp_path):
    tree = ast.parse(LAUNCH_FILE.read_text(encoding='utf-8'))
    imported = {(n.module, a.name) for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
                for a in n.names}
    assert {('truss_bringup.experiment', f) for f in
            ('describe_launch', 'launch_arguments', 'prepare')} <= imported
    # no name, package, executable, parameter or argument written in the file itself
    run = ex.describe(str(tmp_path), PAPER_YAML, (), 'lockstep', 1, live_port=0)
    named = {a for p in run.processes for a in (p.name, p.package, p.executable)}
    named |= {k for p in run.processes for k in p.parameters}
    named |= {k for params in run.tree.values() for k in params}
    named |= {name for name, _, _ in ex.launch_arguments()}
    assert not _string_constants(tree) & named, _string_constants(tree) & named
    # the arguments: one DeclareLaunchArgument per launch_arguments() entry
    (declare,) = _calls(tree, 'DeclareLaunchArgument')
    generate = _function(tree, 'generate_launch_description')
    (comprehension,) = [n for n in ast.walk(generate) if isinstance(n, ast.ListComp)]
    assert declare is comprehension.elt
    assert ast.unparse(comprehension.generators[0].iter) == 'launch_arguments()'
    (opaque,) = _calls(tree, 'OpaqueFunction')
    assert ast.unparse(opaque.keywords[0].value) == 'experiment_actions'
    # the actions: one node and one exit handler for each process of the description
    actions = _function(tree, 'experiment_actions')
    assert _calls(actions, 'describe_launch') and _calls(actions, 'prepare')
    (loop,) = [n for n in ast.walk(actions) if isinstance(n, ast.For)]
    assert ast.unparse(loop.iter) == 'experiment.processes'
    assert _calls(loop, 'node_action') and _calls(loop, 'end_on_exit')
    # Node and LifecycleNode: chosen by process.lifecycle, every field from the process
    node_action = _function(tree, 'node_action')
    (choice,) = [n for n in ast.walk(node_action) if isinstance(n, ast.IfExp)]
    assert ast.unparse(choice) == 'LifecycleNode if process.lifecycle else Node'
    uses = [n for n in ast.walk(tree) if isinstance(n, ast.Name)
            and n.id in ('Node', 'LifecycleNode')]
    assert {id(n) for n in uses} == {id(choice.body), id(choice.orelse)}
    (start,) = [n for n in ast.walk(node_action) if isinstance(n, ast.Call)
                and ast.unparse(n.func) == 'action']
    keywords = {k.arg: ast.unparse(k.value) for k in start.keywords}
    assert keywords == {
        'package': 'process.package', 'executable': 'process.executable',
        'name': 'process.name', 'namespace': 'process.namespace',
        'parameters': '[*process.parameter_files, dict(process.parameters)]',
        'remappings': 'list(process.remappings)', 'output': "'screen'"}
    # the exit handling: OnProcessExit on the action, Shutdown with the description's reason
    handler = _function(tree, 'end_on_exit')
    (on_exit,) = _calls(handler, 'OnProcessExit')
    assert {k.arg: ast.unparse(k.value) for k in on_exit.keywords} == {
        'target_action': 'action', 'on_exit': 'on_exit'}
    assert [ast.unparse(c) for c in ast.walk(handler) if isinstance(c, ast.Call)
            and ast.unparse(c.func) == 'experiment.exit_reason'] == \
        ['experiment.exit_reason(process.name, event.returncode)']
    (shutdown,) = _calls(handler, 'Shutdown')
    assert ast.unparse(shutdown) == 'Shutdown(reason=reason)'


# ------------------------------------------------------------------------ the command
def test_the_command_line_of_a_run_parses_back_to_its_options():
    argv = command('/tmp/x', 2, params=PAPER_YAML, overrides=['a.b=1', 'c.d=2'],
                   mode='realtime', plant='driver_node', live=0, namespace='/rig_a',
                   progress=False, timeout=60)
    args = parser().parse_args(argv)
    assert (args.out, args.periods, args.params, args.overrides, args.mode, args.plant,
            args.live, args.namespace, args.progress, args.timeout) == \
        ('/tmp/x', 2.0, PAPER_YAML, ['a.b=1', 'c.d=2'], 'realtime', 'driver_node', 0,
         '/rig_a', False, 60.0)
    defaults = parser().parse_args(command('/tmp/x', 1))
    assert (defaults.mode, defaults.plant, defaults.live, defaults.namespace,
            defaults.progress) == ('lockstep', 'plant_node', None, '/', True)
    assert live_access(defaults) == {}
    access = {'address': '0.0.0.0', 'allow_remote': True, 'allow_parameter_writes': True}
    opened = parser().parse_args(command('/tmp/x', 1, live=0, live_address='0.0.0.0',
                                         allow_remote=True, allow_parameter_writes=True))
    assert live_access(opened) == access


def test_the_namespace_is_taken_as_a_ros_argument_and_nothing_else():
    assert split_ros_arguments(['--out', 'd', '--ros-args', '-r', '__ns:=/rig_a', '--',
                                '--periods', '1']) == (['--out', 'd', '--periods', '1'],
                                                        '/rig_a')
    assert split_ros_arguments(['--ros-args', '--remap', '__ns:=/b']) == ([], '/b')
    for other in (['-p', 'gamma:=1.0'], ['-r', 'truss/state:=x']):
        with pytest.raises(ValueError, match='takes only the namespace'):
            split_ros_arguments(['--ros-args', *other])


# ------------------------------------------------------------------------ a namespaced run
def test_run_experiment_runs_the_whole_rig_in_a_namespace(blanked, tmp_path):
    """Run plant, controller and recorder in /rig_a, to the end of the run.

    The namespace given as for any ROS node (``--ros-args -r __ns:=/rig_a``; the parsing of
    ``--namespace`` and of this form is tested above). The run reproduces simulate for its
    own (non-default) parameters, and the recording's run_parameters read back without
    --params. It runs with its progress display and blanked logs (test_rewording.py): what
    the runner learns of its processes comes from their status files.
    """
    from blanked_logs import assert_blanked

    from truss_studies.run_log import NamespaceNotFound, read_run
    from truss_studies.tools import recheck
    overrides = ['truss_plant.gamma=0.03', "fuzzy_fl_controller.mode='fl'"]
    result = run_experiment(tmp_path, periods=2, overrides=overrides, timeout=120, wait=240,
                            progress=True, extra=['--ros-args', '-r', '__ns:=/rig_a'])
    assert result.returncode == 0, result.stderr
    for name in ('mcap_recorder', 'fuzzy_fl_controller', 'truss_plant'):
        status = json.loads((tmp_path / f'{name}.status.json').read_text())
        assert status['node'] == f'/rig_a/{name}' and status['final'], status
    mcap = str(tmp_path / 'run.mcap')
    log = read_run(mcap, '/rig_a')
    plant, controller, _ = load_scenario(PAPER_YAML, overrides)
    ref = simulate(plant, controller, 2)
    assert log.steps_recorded() == (4000, 800)
    traj = log.trajectory()
    assert np.array_equal(traj.x, ref.x) and np.array_equal(traj.force, ref.force)
    with pytest.raises(NamespaceNotFound):
        read_run(mcap)
    assert recheck.main([mcap, '--namespace', '/rig_a']) == 0
    assert (tmp_path / 'parameters.yaml').read_text().count('/rig_a/') == 2
    assert (tmp_path / 'trajectory.csv').exists() and (tmp_path / 'metrics.json').exists()
    for name in ('truss_plant', 'fuzzy_fl_controller', 'mcap_recorder'):
        assert_blanked(tmp_path / f'{name}.log')
