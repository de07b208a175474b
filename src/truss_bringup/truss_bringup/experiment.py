"""One experiment, described once: the processes of a closed-loop run and their parameters.

:func:`describe` says which nodes a run starts (recorder, controller, plant and, with a live
view, the live bridge), from which package and executable, in which namespace, whether each
is a lifecycle node, with which parameter files, parameter values and remappings, and where
each writes its status file (:mod:`truss_runtime.status`). ``scripts/run_experiment`` starts
exactly these processes (:mod:`truss_bringup.run_experiment`) and
``launch/experiment.launch.py`` maps them onto ``launch_ros`` actions; neither adds a node or
a parameter of its own. Plain Python: no ``launch`` import.

The files of a run directory ``DIR``: ``parameters.yaml`` (the effective parameter file of
the plant and the controller, :func:`prepare` writes it), the recording (``run.mcap``) and
one ``<name>.status.json`` per process.
"""

from dataclasses import dataclass, field, replace
import os
import re
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from fuzzy_fl_controller.core.controller import Controller
from truss_live.access import ACCESS_PARAMS, check_bind
from truss_plant.core.model import PlantConfig, decimation
from truss_plant.parameters import DRIVER_NODE_PARAMS, PLANT_NODE_PARAMS
from truss_runtime import param_files
from truss_runtime.provenance import git_revision
from truss_runtime.status import read_status
from truss_studies.scenario import CONTROLLER_NODE, PLANT_NODE, configs_from_tree

RECORDER_NODE = 'mcap_recorder'
LIVE_NODE = 'live_bridge'
PLANT_EXECUTABLES = {'plant_node': PLANT_NODE_PARAMS,   # executable: parameters it declares
                     'driver_node': DRIVER_NODE_PARAMS}
TIME_MODES = ('lockstep', 'realtime')
DEFAULT_LIVE_PORT = 8765
# the live bridge's parameters of who may reach it and write (docs/security.md), a run's options
LIVE_ACCESS = tuple(spec.name for spec in ACCESS_PARAMS)
PARAMETERS_FILE = 'parameters.yaml'
_NAMESPACE_TOKEN = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*$')


@dataclass(frozen=True)
class Process:
    """One node of a run, as ``ros2 run`` or ``launch_ros`` starts it.

    ``parameters`` are given on top of ``parameter_files`` (``-p`` values; in a launch file
    a dictionary after the files); ``remappings`` are ``(from, to)`` pairs.
    """

    name: str
    package: str
    executable: str
    namespace: str
    lifecycle: bool
    parameter_files: Tuple[str, ...] = ()
    parameters: Mapping[str, Any] = field(default_factory=dict)
    remappings: Tuple[Tuple[str, str], ...] = ()
    status_file: str = ''

    @property
    def fully_qualified_name(self) -> str:
        """``/<namespace>/<name>``, as ``ros2 node list`` shows it."""
        return self.namespace.rstrip('/') + '/' + self.name

    def ros_arguments(self) -> List[str]:
        """Return the arguments after ``--ros-args`` that start this node as described."""
        args = [] if self.namespace == '/' else ['-r', f'__ns:={self.namespace}']
        for source, target in self.remappings:
            args += ['-r', f'{source}:={target}']
        for path in self.parameter_files:
            args += ['--params-file', path]
        for name, value in self.parameters.items():
            args += ['-p', f'{name}:={ros_value(value)}']
        return args


@dataclass(frozen=True)
class Experiment:
    """A closed-loop run: its processes in start order (the plant last) and what it yields.

    ``steps`` is the number of plant steps of ``periods`` forcing periods 2 pi/Omega and
    ``commands`` the control steps among them (0 for a run without end, ``periods`` 0).
    """

    out: str
    time_mode: str
    periods: float
    namespace: str
    tree: Dict[str, dict]
    parameters_file: str
    parameters_yaml: str
    recording: str
    processes: Tuple[Process, ...]
    plant: PlantConfig
    controller: Controller
    steps: int
    commands: int

    @property
    def lockstep(self) -> bool:
        """True for a lockstep run (one plant step per answered request)."""
        return self.time_mode == 'lockstep'

    @property
    def final_process(self) -> str:
        """The process whose exit ends the run: the plant, once its periods are simulated."""
        return PLANT_NODE

    def process(self, name: str) -> Process:
        """Return the process named ``name``; KeyError if the run has none."""
        for p in self.processes:
            if p.name == name:
                return p
        raise KeyError(name)

    def with_parameters(self, name: str, **values: Any) -> 'Experiment':
        """Return a copy with ``values`` added to the parameters of process ``name``."""
        target = self.process(name)
        changed = replace(target, parameters={**target.parameters, **values})
        return replace(self, processes=tuple(changed if p is target else p
                                             for p in self.processes))

    def exit_reason(self, name: str, code: int) -> str:
        """Say why the run ends when process ``name`` exited with ``code``, naming it.

        The plant's exit with code 0 is the end of a run; any other exit is a failure, with
        the reason of the node's fault from its status file (:func:`exit_report`).
        """
        if name == self.final_process and code == 0:
            return f'{name} exited with code 0: the run is over'
        return exit_report(name, code, read_status(self.process(name).status_file),
                           early=name != self.final_process)


def ros_value(value: Any) -> str:
    """Write ``value`` as the text of ``-p name:=VALUE`` that rcl parses back to it."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(ros_value(v) for v in value) + ']'
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    return repr(value)


def exit_report(name: str, code: int, status: Mapping[str, Any], early: bool = False) -> str:
    """Report an exit: ``'<name> exited [early ]with code <code>[: <reason>]'``.

    The reason is the node's fault (``status['fault']``), or why it refused to configure
    (``status['refusal']``) when it never got past ``unconfigured``.
    """
    reason = status.get('fault') or (status.get('refusal')
                                     if status.get('lifecycle_state') == 'unconfigured' else None)
    when = 'early ' if early else ''
    return f'{name} exited {when}with code {code}' + (f': {reason}' if reason else '')


def normalize_namespace(namespace: str) -> str:
    """Return the absolute form of a namespace: ``'rig_a'``, ``'/rig_a/'`` -> ``'/rig_a'``.

    ``''`` is the root namespace ``'/'``; ValueError for a name that is not a ROS namespace.
    """
    tokens = [t for t in namespace.split('/') if t]
    bad = [t for t in tokens if not _NAMESPACE_TOKEN.match(t)]
    if bad or '//' in namespace.rstrip('/'):
        raise ValueError(f"namespace {namespace!r} is not a ROS namespace (tokens of letters, "
                         'digits and underscores, not starting with a digit)')
    return '/' + '/'.join(tokens)


def build_parameter_tree(params_file: Optional[str], overrides: Sequence[str], mode: str,
                         periods: float, live: bool = False, autostart: bool = True) -> dict:
    """Return the parameter tree of plant and controller for a run.

    The user's file, the overrides, the time mode, the length (the plant ends the run after
    ``periods``, if > 0) and the handshake counts (each loop topic has the peer and the
    recorder, and the live bridge with ``live``, as readers).
    """
    readers = 3 if live else 2
    done = 'true' if periods > 0 else 'false'
    extra = [f'/**.time_mode={mode}', f'{PLANT_NODE}.periods={float(periods)!r}',
             f'{PLANT_NODE}.shutdown_when_done={done}',
             f'{PLANT_NODE}.expected_subscribers={readers}',
             f'{CONTROLLER_NODE}.expected_subscribers={readers}']
    if not autostart:
        extra += [f'{PLANT_NODE}.autostart=false', f'{CONTROLLER_NODE}.autostart=false']
    return param_files.apply_overrides(param_files.load_parameter_file(params_file),
                                       list(overrides) + extra)


def describe(out: str, params_file: Optional[str] = None, overrides: Sequence[str] = (),
             time_mode: str = 'lockstep', periods: float = 0.0, plant: str = 'plant_node',
             live_port: Optional[int] = None, namespace: str = '/', autostart: bool = True,
             recording: str = 'run.mcap',
             live_access: Optional[Mapping[str, Any]] = None) -> Experiment:
    """Describe a closed-loop run into directory ``out``, every parameter validated.

    Parameters
    ----------
    out : str
        Run directory: ``parameters.yaml``, the recording and the status files go there.
    params_file, overrides : str or None, sequence of str
        The user's ROS 2 parameter file and ``NODE.PARAM=VALUE`` overrides.
    time_mode : str
        ``'lockstep'`` or ``'realtime'`` (``/**.time_mode`` of both nodes).
    periods : float
        Forcing periods 2 pi/Omega to simulate, then the plant exits; 0: until stopped.
    plant : str
        Plant-side executable of ``truss_plant``: ``'plant_node'`` or ``'driver_node'``.
    live_port : int or None
        Also run the live bridge on this TCP port (0: a free one); None: no live view.
    namespace : str
        Namespace of every node of the run (``'/'``: the root namespace).
    autostart : bool
        Plant and controller configure and activate themselves at start.
    recording : str
        The MCAP file, relative to ``out`` (or absolute).
    live_access : mapping, optional
        Values of the live bridge's :data:`LIVE_ACCESS` parameters (the others keep their
        defaults: 127.0.0.1, no remote access, no parameter writes); needs ``live_port``.

    Returns
    -------
    Experiment
        Raises ValueError (a parameter error among them) for anything that cannot run.
    """
    if time_mode not in TIME_MODES:
        raise ValueError(f"time mode {time_mode!r}: expected one of {', '.join(TIME_MODES)}")
    if plant not in PLANT_EXECUTABLES:
        raise ValueError(f"plant executable {plant!r}: expected one of "
                         f"{', '.join(sorted(PLANT_EXECUTABLES))}")
    if periods < 0:
        raise ValueError(f'periods = {periods!r}: expected >= 0')
    ns = normalize_namespace(namespace)
    if live_access and live_port is None:
        raise ValueError(f"the live view's {', '.join(sorted(live_access))} need a live view "
                         '(--live)')
    access = live_access_parameters(live_access or {})
    tree = build_parameter_tree(params_file, overrides, time_mode, periods,
                                live_port is not None, autostart)
    plant_config, controller = configs_from_tree(tree, PLANT_EXECUTABLES[plant])
    steps = plant_config.steps_for_periods(periods) if periods > 0 else 0
    commands = steps // decimation(plant_config.plant_rate_factor,
                                   controller.config.control_rate_factor)
    parameters_file = os.path.join(out, PARAMETERS_FILE)
    recording_path = os.path.join(out, recording)

    def status(name):
        return os.path.join(out, f'{name}.status.json')
    metadata = [f'time_mode={time_mode}', f'periods={float(periods)}',
                f'git_revision={git_revision()}']
    recorder = Process(RECORDER_NODE, 'truss_recording', 'recorder_node', ns, False,
                       parameters={'output': recording_path,
                                   'run_parameters_file': parameters_file,
                                   'last_step': steps - 1, 'run_metadata': metadata,
                                   'status_file': status(RECORDER_NODE)},
                       status_file=status(RECORDER_NODE))
    nodes = [Process(name, package, executable, ns, True, (parameters_file,),
                     {'status_file': status(name)}, status_file=status(name))
             for name, package, executable in (
                 (CONTROLLER_NODE, 'fuzzy_fl_controller', 'controller_node'),
                 (PLANT_NODE, 'truss_plant', plant))]
    live = []
    if live_port is not None:
        live = [Process(LIVE_NODE, 'truss_live', 'live_bridge', ns, False,
                        parameters={'port': int(live_port), **access,
                                    'parameter_nodes': [nodes[0].fully_qualified_name],
                                    'status_file': status(LIVE_NODE)},
                        status_file=status(LIVE_NODE))]
    return Experiment(out, time_mode, float(periods), ns, tree, parameters_file,
                      param_files.to_parameter_yaml(param_files.in_namespace(tree, ns)),
                      recording_path, tuple(live + [recorder] + nodes), plant_config,
                      controller, steps, commands)


def live_access_parameters(values: Mapping[str, Any]) -> Dict[str, Any]:
    """Return every :data:`LIVE_ACCESS` parameter of the live bridge: ``values`` or default.

    Each value is checked as the bridge checks it (its ``ParamSpec``, then the bind rule of
    :func:`truss_live.access.check_bind`), so a run the bridge would refuse never starts.
    ValueError naming the parameter otherwise.
    """
    specs = {s.name: s for s in ACCESS_PARAMS}
    unknown = sorted(set(values) - set(specs))
    if unknown:
        raise ValueError(f"live view option {', '.join(unknown)}: expected one of "
                         f"{', '.join(LIVE_ACCESS)}")
    checked = {name: specs[name].coerce(values[name]) if name in values else spec.default
               for name, spec in specs.items()}
    check_bind(checked['address'], checked['allow_remote'])
    return checked


def prepare(experiment: Experiment) -> None:
    """Make the run directory and write its ``parameters.yaml``.

    Removes the status files an earlier attempt left there. FileExistsError if the recording
    exists (a run is never overwritten), before anything is written.
    """
    if os.path.exists(experiment.recording):
        raise FileExistsError(f'{experiment.recording} exists; choose a new run directory')
    os.makedirs(experiment.out or '.', exist_ok=True)
    for p in experiment.processes:
        if os.path.exists(p.status_file):
            os.unlink(p.status_file)
    with open(experiment.parameters_file, 'w', encoding='utf-8') as f:
        f.write(experiment.parameters_yaml)


# ------------------------------------------------------------------------ launch arguments
def launch_arguments() -> List[Tuple[str, str, str]]:
    """Return (name, default, description) of each argument of ``experiment.launch.py``."""
    return [
        ('params_file', param_files.packaged_parameter_file('truss_bringup'),
         'ROS 2 parameter file of plant and controller'),
        ('time_mode', 'lockstep', "'lockstep' or 'realtime'"),
        ('periods', '0.0', 'forcing periods to simulate, then the launch ends (0: until '
         'Ctrl-C)'),
        ('output', 'run.mcap', 'MCAP file the recorder writes (must not exist); '
         'parameters.yaml and the status files go beside it'),
        ('plant', 'plant_node', "plant-side executable of truss_plant: 'plant_node' or "
         "'driver_node'"),
        ('autostart', 'true', 'configure and activate plant and controller at start '
         '(false: they wait unconfigured for ros2 lifecycle set)'),
        ('namespace', '', 'namespace of every node of the run (e.g. rig_a)'),
        ('live', '', 'also start the live bridge on this port (0: a free one; empty: none)'),
        ('live_address', '127.0.0.1', 'address the live bridge binds (one other hosts can '
         'reach needs allow_remote:=true)'),
        ('allow_remote', 'false', 'let the live bridge bind an address other hosts can reach '
         '(docs/security.md)'),
        ('allow_parameter_writes', 'false', "let the live view's clients set the controller's "
         'parameters (docs/security.md)'),
    ]


def describe_launch(arguments: Mapping[str, str]) -> Experiment:
    """Describe the run of the launch arguments' values (:func:`describe`).

    The values are strings, as ``ros2 launch`` has them: ``periods:=2``, ``autostart:=false``,
    ``namespace:=rig_a``, ``live:=8765`` (empty: no live bridge), ``allow_remote:=true``.
    """
    output = arguments['output']
    live = arguments['live'].strip()
    defaults = {name: default for name, default, _ in launch_arguments()}
    access = {'address': arguments['live_address'].strip(),
              'allow_remote': _flag(arguments, 'allow_remote'),
              'allow_parameter_writes': _flag(arguments, 'allow_parameter_writes')}
    if not live:
        given = [name for name in ('live_address', 'allow_remote', 'allow_parameter_writes')
                 if arguments[name].strip().lower() != defaults[name]]
        if given:
            raise ValueError(f"{', '.join(given)}: the live view's options need live:=PORT")
    return describe(os.path.dirname(output) or '.', arguments['params_file'] or None, (),
                    arguments['time_mode'], float(arguments['periods']), arguments['plant'],
                    int(live) if live else None, arguments['namespace'] or '/',
                    _flag(arguments, 'autostart'), os.path.basename(output),
                    access if live else None)


def _flag(arguments: Mapping[str, str], name: str) -> bool:
    """Return the launch argument ``name`` (``true`` or ``false``) as a bool; ValueError."""
    flag = arguments[name].strip().lower()
    if flag not in ('true', 'false'):
        raise ValueError(f'{name}:={arguments[name]}: expected true or false')
    return flag == 'true'
