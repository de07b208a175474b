"""Managed (lifecycle) nodes with the project's fault path, as ROS hardware drivers are.

:class:`ManagedNode` is an ``rclpy.lifecycle`` node (the standard states, transitions and
services ``~/get_state``, ``~/change_state``, ``~/get_available_transitions``) that maps the
transitions onto four hooks of the node (plant side and controller):

* ``configure(params)``: build what the parameters describe (adapter, publishers,
  subscriptions) and connect (the adapter's ``open``); a ``ValueError``/``StartupError``
  refuses the configuration (FAILURE, the node stays ``unconfigured``), any other exception
  is a fault (ERROR, then ``on_error``);
* ``activate()``: start stepping / controlling; an exception is a fault;
* ``deactivate()``: stop the loops and make the output safe (``safe_force`` written, the
  safe command), keeping the connection; never raises;
* ``release()``: destroy what ``configure`` built, closing the adapter; never raises.

``cleanup`` calls ``release``; ``shutdown`` (from any state) ``deactivate`` and ``release``,
and the process ends (``finalized``);
``on_error`` (ros2_control's semantics) ``deactivate`` (the safe output where it can still be
written), ``release``, reports it and ends in ``unconfigured``.

The fault path: :meth:`fault` (executor thread) is called for any exception of the adapter
or a loop tick and when the heartbeat (a steady executor timer, every
``HEARTBEAT_PERIOD``, while the node is active: there are loops to check only then) finds a
loop thread that stopped by itself. It logs the reason and
the counters, publishes ``/diagnostics`` at level ERROR with the reason at once (and in
every period until a configure succeeds), and takes the node through ``deactivate`` (which
returns ERROR) to ``on_error``. The node's ``exit_code`` is 1 while such a fault was not
followed by a successful configure; with ``shutdown_on_fault`` the process then ends.

A parameter whose spec is read-only needs a reconfiguration: it is refused while the node is
configured (inactive or active), with the reason, and takes effect at the next configure.
``autostart`` (default true) configures and activates the node at start; a failing
autostart ends the process as a bad parameter does (:class:`StartupError`, exit code 2).
"""

import traceback
from typing import Callable, Dict, Optional, Sequence

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from truss_runtime.clocks import steady_clock
from truss_runtime.diagnostics import CounterDiagnostics
from truss_runtime.errors import HardwareError
from truss_runtime.params import ParamSpec
from truss_runtime.ros_params import declare_validated, on_parameter_change, validated_values
from truss_runtime.spin import StartupError
from truss_runtime.status import StatusFile

HEARTBEAT_PERIOD = 0.02          # s of steady time between the executor's checks of the loops
SHUTDOWN_GRACE = 0.3             # s the process lives on after a shutdown transition, so the
#                                  answer to its ~/change_state call goes out first
START_ONLY_PARAMETERS = ('autostart',)    # read at start only, read-only for ROS


class ManagedNode(LifecycleNode):
    """Lifecycle node base of the plant and the controller; see the module docstring.

    A subclass calls ``super().__init__``, sets up its counters, then :meth:`start_managed`
    at the end of its constructor; it implements ``configure``, ``activate``,
    ``deactivate``, ``release`` and ``loops()`` (the RateLoops running now, for the
    heartbeat), and ``apply_changes(changes)`` for parameters changed at run time.

    Parameters
    ----------
    name : str
        The node's name.
    specs : sequence of ParamSpec
        The node's parameters, declared at once from its overrides.
    check : callable
        ``check(values)`` raises ValueError for values that are valid one by one but not
        together; called at start, at each configure and for each run-time change.

    Raises
    ------
    StartupError
        For an unknown parameter or an invalid value given at start.
    """

    def __init__(self, name: str, specs: Sequence[ParamSpec], check: Callable[[dict], None]):
        super().__init__(name)
        self.specs = list(specs)
        self._check_values = check
        self.params = declare_validated(self, self.specs, check, START_ONLY_PARAMETERS)
        self.reconfigure_only = {s.name for s in self.specs
                                 if s.read_only and s.name not in START_ONLY_PARAMETERS}
        on_parameter_change(self, self.specs, lambda: self.params, self._check_change,
                            self._apply_changes)
        self.fault_reason: Optional[str] = None
        self.faults = 0
        self.shutdown_on_fault = False
        self.done = False
        self.diagnostics: Optional[CounterDiagnostics] = None
        self._refusal: Optional[str] = None
        self._live: Callable[[], dict] = dict
        self._destroying = False
        self._heartbeat_timer = None
        self.status = StatusFile(self.params.get('status_file', ''),
                                 self.get_fully_qualified_name())
        self.status.update(lifecycle_state='unconfigured', fault=None)

    def start_managed(self, counters: Dict[str, int], fault_keys: Sequence[str],
                      hardware_id: str = '', live: Callable[[], dict] = dict) -> None:
        """Start diagnostics and, with ``autostart``, configure and activate.

        Parameters
        ----------
        counters : dict
            The node's counters, by name; published on ``/diagnostics`` and in the status.
        fault_keys : sequence of str
            Counters that put the diagnostics at WARN while non-zero.
        hardware_id : str
            The DiagnosticStatus's hardware_id.
        live : callable
            Returns more values to publish with the counters, read at each publication.

        Raises
        ------
        StartupError
            If ``autostart`` is true and the configure or the activate fails.
        """
        self.counters = counters
        self._live = live
        self.diagnostics = CounterDiagnostics(
            self, counters, fault_keys, hardware_id,
            live=lambda: dict(live(), lifecycle_state=self.lifecycle_state), status=self.status)
        if not self.params['autostart']:
            self.get_logger().info('autostart false: unconfigured, waiting for configure')
            return
        for transition in (self.trigger_configure, self.trigger_activate):
            if transition() != TransitionCallbackReturn.SUCCESS:
                raise StartupError(self._refusal or self.fault_reason
                                   or f'{transition.__name__} failed')

    # --- state --------------------------------------------------------------------------
    @property
    def lifecycle_state(self) -> str:
        """Label of the current lifecycle state ('unconfigured', 'inactive', 'active', ...)."""
        return self._state_machine.current_state[1]

    @property
    def active(self) -> bool:
        """Whether the node is in the active state."""
        return self.lifecycle_state == 'active'

    @property
    def exit_code(self) -> int:
        """Exit code for spin_node: 1 after a fault not followed by a successful configure."""
        return 1 if self.fault_reason is not None else 0

    # --- parameters ---------------------------------------------------------------------
    def _check_change(self, merged: dict) -> None:
        changed = sorted(name for name in self.reconfigure_only
                         if merged.get(name) != self.params.get(name))
        state = self.lifecycle_state
        if changed and state != 'unconfigured':
            raise ValueError(f"parameter '{changed[0]}' needs a reconfiguration: refused while "
                             f'the node is {state} (deactivate and cleanup first)')
        self._check_values(merged)

    def _apply_changes(self, changes: dict) -> None:
        self.apply_changes(changes)

    def apply_changes(self, changes: dict) -> None:
        """Take parameters changed at run time (a subclass's hook; the default stores them).

        Parameters
        ----------
        changes : dict
            The changed parameters, by name, already validated and set on the node.
        """
        self.params.update(changes)

    # --- transitions --------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Validate the parameters and call ``configure`` (transition configure).

        Returns SUCCESS; FAILURE when the configuration is refused (ValueError,
        StartupError), the node then stays ``unconfigured``; ERROR on any other exception
        (a fault).
        """
        self._refusal = None
        try:
            self.params = validated_values(self, self.specs, self._check_values)
            self.configure(self.params)
        except (ValueError, StartupError) as exc:
            self._refusal = str(exc)
            self.status.update(refusal=self._refusal)
            self.get_logger().error(f'configure refused: {exc}')
            self.release()
            return TransitionCallbackReturn.FAILURE
        except Exception as exc:
            self._record_fault(f'configure: {type(exc).__name__}: {exc}', exc)
            return TransitionCallbackReturn.ERROR
        self.fault_reason = None
        self.diagnostics.fault = None
        self.status.update(lifecycle_state='inactive', fault=None)
        self.get_logger().info('configured')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Call ``activate`` (transition activate) and start the heartbeat.

        Returns SUCCESS, or ERROR if ``activate`` raised (a fault).
        """
        try:
            self.activate()
        except Exception as exc:
            self._record_fault(f'activate: {type(exc).__name__}: {exc}', exc)
            return TransitionCallbackReturn.ERROR
        self._heartbeat_timer = self.create_timer(HEARTBEAT_PERIOD, self._heartbeat,
                                                  clock=steady_clock())
        self.status.update(lifecycle_state='active')
        self.get_logger().info('activated')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Call ``deactivate`` (transition deactivate, also the fault path's first step).

        Returns SUCCESS, or ERROR while the node has a fault, which leads on to
        ``on_error``.
        """
        self._stop_heartbeat()
        self.deactivate()
        if self.fault_reason is not None:
            return TransitionCallbackReturn.ERROR      # the fault path: on to on_error
        self.status.update(lifecycle_state='inactive')
        self.get_logger().info('deactivated: output safe, stepping stopped')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Call ``release`` (transition cleanup).

        Returns SUCCESS.
        """
        self.release()
        self.status.update(lifecycle_state='unconfigured')
        self.get_logger().info('cleaned up')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Call ``deactivate`` and ``release``; the process ends SHUTDOWN_GRACE s later.

        Returns SUCCESS.
        """
        self._stop_heartbeat()
        self.deactivate()
        self.release()
        self.status.update(lifecycle_state='finalized')
        self.get_logger().info(f'shut down from {state.label}')
        if self._destroying:
            return TransitionCallbackReturn.SUCCESS     # spin_node is already done with us
        # finalized: the process ends (spin_node) SHUTDOWN_GRACE later, so that the answer to
        # this ~/change_state call is taken before the process exits
        self._end_timer = self.create_timer(SHUTDOWN_GRACE, self._end, clock=steady_clock())
        return TransitionCallbackReturn.SUCCESS

    def _end(self) -> None:
        self.destroy_timer(self._end_timer)
        self.done = True

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Make the output safe, release, report the fault and end ``unconfigured``.

        With ``shutdown_on_fault`` the process then ends.

        Parameters
        ----------
        state : LifecycleState
            The state the failed transition started from.

        Returns
        -------
        TransitionCallbackReturn
            SUCCESS (the node goes to ``unconfigured``).
        """
        self._stop_heartbeat()
        self.deactivate()
        self.release()
        self.get_logger().error(f'on_error: {self.fault_reason}; output made safe, '
                                'connection closed, unconfigured')
        self.status.update(lifecycle_state='unconfigured')
        self.diagnostics.publish()
        if self.shutdown_on_fault:
            self.done = True
        return TransitionCallbackReturn.SUCCESS

    # --- the fault path -----------------------------------------------------------------
    def _record_fault(self, reason: str, exc: Optional[BaseException] = None) -> None:
        if self.fault_reason is None:
            self.fault_reason = reason
        self.faults += 1
        detail = ''
        if exc is not None and not isinstance(exc, HardwareError):
            # a HardwareError is the hardware's own report, its reason says it all; anything
            # else is a bug somewhere, and its traceback says where
            detail = '\n' + ''.join(traceback.format_exception(type(exc), exc,
                                                               exc.__traceback__)).rstrip()
        self.get_logger().error(f'FAULT: {reason}; ' + ', '.join(
            f'{k} {v}' for k, v in self.counters.items()) + detail)
        self.diagnostics.fault = self.fault_reason
        self.status.update(fault=self.fault_reason)
        self.diagnostics.publish()

    def fault(self, reason: str, exc: Optional[BaseException] = None) -> None:
        """Take the fault path: report ``reason``, then deactivate -> on_error.

        Call it on the executor thread. Does nothing if the node has a fault already and is
        not active (that fault was handled).

        Parameters
        ----------
        reason : str
            Why; it becomes the node's fault (logged, on ``/diagnostics``, in the status).
        exc : BaseException, optional
            The exception, if any; logged with its traceback unless a HardwareError.
        """
        if self.fault_reason is not None and not self.active:
            return                                    # already handled
        self._record_fault(reason, exc)
        if self.active:
            self.trigger_deactivate()

    def guarded(self, callback: Callable) -> Callable:
        """Wrap an executor callback so that any exception it raises becomes a :meth:`fault`.

        Parameters
        ----------
        callback : callable
            The callback.

        Returns
        -------
        callable
            The wrapper, taking the callback's arguments.
        """
        def run(*args):
            try:
                return callback(*args)
            except Exception as exc:
                self.fault(f'{callback.__name__}: {type(exc).__name__}: {exc}', exc)
        return run

    def _stop_heartbeat(self) -> None:
        if self._heartbeat_timer is not None:
            self.destroy_timer(self._heartbeat_timer)
            self._heartbeat_timer = None

    def _heartbeat(self) -> None:
        if not self.active:
            return
        for loop in self.loops():
            if loop.failed:
                exc = loop.error
                why = f'{type(exc).__name__}: {exc}' if exc is not None else 'stopped'
                self.fault(f'{loop.name} thread died: {why}', exc)
                return

    def loops(self) -> Sequence:
        """Return the RateLoops of the node that run now (a subclass's hook).

        Returns
        -------
        sequence of RateLoop
            The loops the heartbeat checks; none by default.
        """
        return ()

    def destroy_node(self) -> None:
        """Shut down unless finalized, record the counters once, then destroy the node.

        The shutdown transition makes the output safe and closes the connection; the final
        counters are logged and written to the status file with ``final`` true.
        """
        self._destroying = True
        if self.lifecycle_state != 'finalized':
            try:
                self.trigger_shutdown()
            except Exception as exc:       # a state with no shutdown transition
                self.get_logger().warn(f'shutdown transition: {exc}')
                self.deactivate()
                self.release()
        counters = dict(self.counters, **self._live())
        self.get_logger().info('shutting down; ' + ', '.join(
            f'{k} {v}' for k, v in counters.items())
            + (f'; FAULTED: {self.fault_reason}' if self.fault_reason else ''))
        self.status.update(counters=counters, fault=self.fault_reason,
                           exit_code=self.exit_code, final=True)
        super().destroy_node()
