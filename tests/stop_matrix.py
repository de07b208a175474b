"""The processes of tests/test_stops.py, all started at once, each brought to its state.

Every case is a process of its own (a stop ends it), in a namespace of its own, so that no
two meet: the managed nodes in each state for each signal, the plain processes, the ones
made slow by tests/slow_stop.py, and one ``truss_device`` per UDP driver that connects.
A process that needs no peer (the unconfigured ones, the plain and the slow ones) runs with
ROS discovery off (``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF``): forty participants that all
discover one another take twice the CPU time to start. The others share the module's ROS
domain with the test's probe node, which configures the inactive ones and, in the active
cases, plays the peer: it commands the plant side and feeds states to the controller.
"""

import contextlib
from dataclasses import dataclass
import os
import sys
import time
from typing import Dict, Optional

from conftest import PAPER_YAML, ROOT, wait_for

SAFE_FORCE = 0.05             # the plant side's safe_force here, not 0: told apart from close()
COMMANDED = 0.2               # the force the probe commands
SECONDS_PER_TAU = 10.0        # realtime loops at a tenth of the paper's rate: less CPU time
MANAGED = {                   # kind: (package, executable, node name, its own arguments)
    'plant_node': ('truss_plant', 'plant_node', 'truss_plant', ()),     # lockstep (paper.yaml)
    'driver_sim_lockstep': ('truss_plant', 'driver_node', 'truss_plant', ()),
    'driver_sim_realtime': ('truss_plant', 'driver_node', 'truss_plant',
                            ('-p', 'time_mode:=realtime')),
    'driver_udp_realtime': ('truss_plant', 'driver_node', 'truss_plant',
                            ('-p', 'time_mode:=realtime', '-p', 'adapter:=udp')),
    'controller_node': ('fuzzy_fl_controller', 'controller_node', 'fuzzy_fl_controller',
                        ('-p', 'time_mode:=realtime')),
}
STATES = ('active', 'inactive', 'unconfigured')
SIGNALS = ('SIGINT', 'SIGTERM')
PLAIN = ('recorder_node', 'live_bridge', 'truss_device')
# second-signal cases: (kind, first signal, second signal)
SECOND = [(kind, 'SIGINT', 'SIGINT') for kind in ('plant_node', 'recorder_node', 'live_bridge',
                                                  'truss_device')]
SECOND += [('plant_node', 'SIGINT', 'SIGTERM')]       # as ros2 launch escalates
SLOW_STOP = os.path.join(ROOT, 'tests', 'slow_stop.py')
# kind: (method slowed down where the shutdown starts, entry point, arguments)
SLOW = {
    'plant_node': ('truss_runtime.managed_node:ManagedNode.destroy_node',
                   'truss_plant.plant_node:main', ('--ros-args', '-p', 'autostart:=false')),
    'recorder_node': ('truss_recording.recorder_node:McapRecorderNode.destroy_node',
                      'truss_recording.recorder_node:main', ('--ros-args',)),
    'live_bridge': ('truss_live.live_bridge:LiveBridgeNode.destroy_node',
                    'truss_live.live_bridge:main', ('--ros-args', '-p', 'port:=0')),
    'truss_device': ('truss_plant.hardware.device:TrussDevice.close',
                     'truss_plant.tools.truss_device:main', ()),
}
TRANSITION = ('truss_plant.plant_node:TrussPlantNode.configure', 'truss_plant.plant_node:main')


@dataclass
class Case:
    """One process of the matrix: what a test signals and checks."""

    name: str
    proc: object                                     # a NodeProcess
    namespace: str = '/'
    node: str = ''                                   # the managed node's name in namespace
    device: Optional[object] = None                  # the UDP driver's Device
    peer: Optional[object] = None                    # active cases: the probe as its peer
    mark: str = ''                                   # slow cases: written in the slow method
    output: str = ''                                 # the recorder's file
    status_path: str = ''                            # truss_device's (--status-file)
    release: str = ''                                # transition cases: lets it go on

    def status(self) -> dict:
        """Return what the process last wrote to its status file."""
        from truss_runtime.status import read_status
        return read_status(self.status_path or self.proc.status_path)

    def log(self) -> str:
        """Return the process's output so far (stdout and stderr)."""
        with open(self.proc.log_path, encoding='utf-8', errors='replace') as f:
            return f.read()


@contextlib.contextmanager
def discovery_off(off: bool = True):
    """Start processes with ROS discovery off (no peers at all) inside the block."""
    previous = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')
    if off:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'OFF'
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
        else:
            os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = previous


def _managed_args(kind: str, state: str, namespace: str, device=None) -> list:
    _, _, _, extra = MANAGED[kind]
    args = ['--params-file', PAPER_YAML, '-r', f'__ns:={namespace}',
            '-p', f"autostart:={'true' if state == 'active' else 'false'}",
            '-p', f'seconds_per_tau:={SECONDS_PER_TAU}', *extra]
    if kind != 'controller_node':     # no timeout writes safe_force in a test: only a stop
        args += ['-p', 'expected_subscribers:=0', '-p', f'safe_force:={SAFE_FORCE}',
                 '-p', 'lockstep_timeout:=0.5', '-p', 'command_timeout:=30.0']
    if device is not None:       # a read timeout of a few of the slower periods
        args += ['-p', f'device_address:={device.address}', '-p', 'device_read_timeout:=0.5']
    return args


class Matrix:
    """Every case of tests/test_stops.py, started in ``directory`` (see the module docstring)."""

    def __init__(self, directory):
        self.directory = directory
        self.managed: Dict[tuple, Case] = {}
        self.plain: Dict[tuple, Case] = {}
        self.second: Dict[tuple, Case] = {}
        self.transition: Dict[str, Case] = {}
        self.devices = []
        self.udp_devices: Dict[tuple, object] = {}     # (state, signal): a UDP driver's

    # --- starting -----------------------------------------------------------------------
    def _node(self, name: str, package: str, executable: str, args, off: bool):
        from truss_runtime.processes import NodeProcess, status_path_for
        log = str(self.directory / f'{name}.log')
        proc = NodeProcess(name, package, executable, list(args), log, status_path_for(log))
        with discovery_off(off):
            proc.start()
        return proc

    def _slow(self, name: str, slow: str, entry: str, args, status: bool = True,
              release: str = ''):
        from truss_runtime.processes import NodeProcess, status_path_for
        log = str(self.directory / f'{name}.log')
        mark = str(self.directory / f'{name}.mark.json')
        command = [sys.executable, SLOW_STOP, '--slow', slow, '--main', entry, '--mark', mark,
                   '--release', release, '--', *args]
        proc = NodeProcess.from_command(name, command, log,
                                        status_path_for(log) if status else None)
        with discovery_off():
            proc.start()
        return proc, mark

    def _device(self, name: str):
        from udp_device import Device
        # a command timeout of a few of the slower periods
        device = Device(self.directory, name, SECONDS_PER_TAU, 0, '--command-timeout', '0.5',
                        wait=False)
        self.devices.append(device)
        return device

    def start(self) -> None:
        """Start every process but the active ones (:meth:`start_active`).

        The UDP drivers start once their devices listen.
        """
        self.udp_devices = {(state, sig): self._device(f'device-udp-{state}-{sig}')
                            for state in ('inactive', 'active') for sig in SIGNALS}
        for sig in SIGNALS:
            name = f'truss_device-{sig}'
            device = self._device(name)
            self.plain['truss_device', sig] = Case(name, device.proc,
                                                   status_path=device.status_path)
        for kind in MANAGED:
            for state in ('inactive', 'unconfigured'):
                if kind == 'driver_udp_realtime' and state != 'unconfigured':
                    continue
                for sig in SIGNALS:
                    self._managed(kind, state, sig)
        for sig in SIGNALS:
            name = f'recorder_node-{sig}'
            output = str(self.directory / f'{name}.mcap')
            proc = self._node(name, 'truss_recording', 'recorder_node',
                              ['-r', f'__ns:=/recorder_{sig.lower()}', '-p',
                               f'output:={output}'], off=True)
            self.plain['recorder_node', sig] = Case(name, proc, output=output)
            name = f'live_bridge-{sig}'
            proc = self._node(name, 'truss_live', 'live_bridge',
                              ['-r', f'__ns:=/live_{sig.lower()}', '-p', 'port:=0'], off=True)
            self.plain['live_bridge', sig] = Case(name, proc)
        for kind, first, second in SECOND:
            slow, entry, args = SLOW[kind]
            name = f'slow_{kind}-{first}-{second}'
            if kind == 'truss_device':
                status_path = str(self.directory / f'{name}.status.json')
                args = ('--port', '0', '--params-file', PAPER_YAML, '--priority', '0',
                        '--status-file', status_path)
            elif kind == 'recorder_node':
                args += ('-p', f"output:={self.directory / f'{name}.mcap'}")
            proc, mark = self._slow(name, slow, entry, args, status=kind != 'truss_device')
            self.second[kind, first, second] = Case(
                name, proc, mark=mark, status_path=status_path if kind == 'truss_device' else '')
        for sig in SIGNALS:             # autostart: the configure of the start is held
            name = f'transition-{sig}'
            release = str(self.directory / f'{name}.release')
            proc, mark = self._slow(name, *TRANSITION, (
                '--ros-args', '--params-file', PAPER_YAML, '-p', 'expected_subscribers:=0',
                '-p', f'safe_force:={SAFE_FORCE}'), release=release)
            self.transition[sig] = Case(name, proc, node='truss_plant', mark=mark,
                                        release=release)
        for sig in SIGNALS:
            device = self.udp_devices['inactive', sig]
            device.wait_listening()
            self._managed('driver_udp_realtime', 'inactive', sig, device)

    def start_active(self) -> None:
        """Start the active cases (last: they are the busy ones, and the first tested)."""
        for kind in MANAGED:
            for sig in SIGNALS:
                device = None
                if kind == 'driver_udp_realtime':
                    device = self.udp_devices['active', sig]
                    device.wait_listening()
                self._managed(kind, 'active', sig, device)

    def _managed(self, kind: str, state: str, sig: str, device=None) -> None:
        package, executable, node, _ = MANAGED[kind]
        name = f'{kind}-{state}-{sig}'
        namespace = f'/{kind}_{state}_{sig.lower()}'
        proc = self._node(name, package, executable,
                          _managed_args(kind, state, namespace, device),
                          off=state == 'unconfigured')
        self.managed[kind, state, sig] = Case(name, proc, namespace, node, device)

    def bring_to_states(self, probe) -> None:
        """Wait until each process runs in its state, and start the active ones.

        The inactive ones are configured; the active cases get their peer at once (it takes
        part once spun).
        """
        from lifecycle_client import change_states
        for case in self.managed.values():
            self._wait_state(case, 'unconfigured')
        self.start_active()
        for (kind, state, sig), case in self.managed.items():
            if state == 'active':
                case.peer = (ControllerPeer(probe, case.namespace) if kind == 'controller_node'
                             else PlantPeer(probe, case.namespace, 'realtime' not in kind))
        inactive = {f'{case.namespace[1:]}/{case.node}': case
                    for (_, state, _), case in self.managed.items() if state == 'inactive'}
        answers = change_states(probe, inactive, 'configure', timeout=10.0)
        for name, case in inactive.items():
            assert answers[name] is not False, f'{case.name}: configure refused'
            self._wait_state(case, 'inactive')
        for (_, state, _), case in self.managed.items():
            if state == 'active':
                self._wait_state(case, 'active')
        running = {'recorder_node': 'output', 'live_bridge': 'address',
                   'truss_device': 'address'}
        for (kind, sig), case in self.plain.items():
            wait_for(lambda: self._alive(case) and case.status().get(running[kind]), 60.0,
                     f'{case.name} running')
        for (kind, _, _), case in self.second.items():
            key = 'lifecycle_state' if kind in MANAGED else running[kind]
            wait_for(lambda: self._alive(case) and case.status().get(key), 60.0,
                     f'{case.name} running')
        for case in self.transition.values():
            wait_for(lambda: self._alive(case) and os.path.exists(case.mark), 60.0,
                     f'{case.name} configuring')

    def _wait_state(self, case: Case, state: str) -> None:
        wait_for(lambda: self._alive(case) and case.status().get('lifecycle_state') == state,
                 60.0, f'{case.name} {state}')

    @staticmethod
    def _alive(case: Case) -> bool:
        assert case.proc.poll() is None, f'{case.name} exited:\n{case.proc.log_tail()}'
        return True

    def all_cases(self):
        """Return every case (devices included)."""
        return [*self.managed.values(), *self.plain.values(), *self.second.values(),
                *self.transition.values(), *(Case(d.proc.name, d.proc) for d in self.devices)]

    def stop(self) -> None:
        """Stop what the tests left running (a failed test's process), devices last."""
        for case in self.all_cases():
            if case.peer is not None:
                case.peer.close()
            if case.proc.process is not None and case.proc.poll() is None:
                case.proc.stop()


class PlantPeer:
    """The probe as the controller of one plant side: every state answered with COMMANDED.

    It takes the newest state only (so that it answers no stale one after a pause).
    """

    def __init__(self, probe, namespace: str, lockstep: bool):
        from truss_msgs.msg import ForceCommand, TrussState
        from truss_runtime.contract import COMMAND, LATEST_QOS, STATE
        self.probe, self.lockstep, self.command_class = probe, lockstep, ForceCommand
        self.applied = 0                 # states whose applied force is COMMANDED
        self.pub = probe.create_publisher(ForceCommand, f'{namespace}/{COMMAND.name}',
                                          COMMAND.qos)
        self.sub = probe.create_subscription(TrussState, f'{namespace}/{STATE.name}',
                                             self._on_state, LATEST_QOS)

    def _on_state(self, msg) -> None:
        self.applied += msg.force == COMMANDED
        if msg.command_requested or not self.lockstep:
            self.pub.publish(self.command_class(header=msg.header, step=msg.step,
                                                force=COMMANDED))

    def engaged(self) -> bool:
        """Whether the plant side applies the commanded force."""
        return self.applied > 0

    def spin(self) -> None:
        self.probe.executor_for_test.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.probe.destroy_subscription(self.sub)
        self.probe.destroy_publisher(self.pub)


class ControllerPeer:
    """The probe as the plant of one controller: a fresh state at every spin."""

    def __init__(self, probe, namespace: str):
        from truss_msgs.msg import ControllerStatus, ForceCommand, TrussState
        from truss_runtime.contract import COMMAND, STATE, STATUS
        self.probe, self.state_class, self.step = probe, TrussState, 0
        self.commands, self.statuses = [], []
        self.pub = probe.create_publisher(TrussState, f'{namespace}/{STATE.name}', STATE.qos)
        self.subs = [probe.create_subscription(ForceCommand, f'{namespace}/{COMMAND.name}',
                                               self.commands.append, COMMAND.qos),
                     probe.create_subscription(ControllerStatus, f'{namespace}/{STATUS.name}',
                                               self.statuses.append, STATUS.qos)]

    def engaged(self) -> bool:
        """Whether the controller controls (a command of its law, not the safe one)."""
        return any(s.fault == '' and s.force != 0.0 for s in self.statuses)

    def spin(self) -> None:
        self.step += 5
        msg = self.state_class(step=self.step, x=0.3)
        msg.header.stamp = self.probe.get_clock().now().to_msg()
        self.pub.publish(msg)
        self.probe.executor_for_test.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        for sub in self.subs:
            self.probe.destroy_subscription(sub)
        self.probe.destroy_publisher(self.pub)


def wait_exit(proc, timeout: float, while_waiting=None) -> int:
    """Wait at most ``timeout`` s for ``proc`` to end, calling ``while_waiting()`` meanwhile.

    Returns its exit code; fails the test if it is still running.
    """
    deadline = time.monotonic() + timeout
    while proc.poll() is None:
        assert time.monotonic() < deadline, \
            f'{proc.name} still running {timeout} s after the signal:\n{proc.log_tail()}'
        if while_waiting is not None:
            while_waiting()
        else:
            time.sleep(0.02)
    return proc.poll()
