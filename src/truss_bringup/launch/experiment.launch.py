"""The closed loop on a full ROS 2 install: the processes scripts/run_experiment starts.

    ros2 launch truss_bringup experiment.launch.py \
        params_file:=/path/to/paper.yaml time_mode:=lockstep periods:=40 output:=run.mcap \
        plant:=plant_node     # or driver_node (the driver template, simulated hardware)
        namespace:=rig_a      # every node of the run in /rig_a
        live:=8765            # also the live bridge for Foxglove, on 127.0.0.1
        allow_parameter_writes:=true    # its clients may set the controller's parameters
        live_address:=0.0.0.0 allow_remote:=true    # other hosts may connect (security.md)

The processes, their parameters and namespace are those of one description,
:func:`truss_bringup.experiment.describe` (here through ``describe_launch``, from the launch
arguments); this file maps each onto a ``launch_ros`` ``Node`` or ``LifecycleNode`` and adds
only the exit handling: any process's exit ends the launch (``Shutdown``, with a reason
naming the process and, for a fault, why). With ``periods`` > 0 the plant exits after that
many forcing periods (``shutdown_when_done``), which ends the run; the others get SIGINT,
the recorder finishes its file. ``periods:=0`` runs until Ctrl-C. ``parameters.yaml`` and
the status files are written beside ``output``; an existing ``output`` is refused.

Plant and controller are lifecycle nodes: with ``autostart:=true`` (default) each configures
and activates itself at start; with ``autostart:=false`` both wait ``unconfigured`` for
``ros2 lifecycle set <node> configure`` and ``activate``.
"""

from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node

from truss_bringup.experiment import describe_launch, launch_arguments, prepare


def node_action(process):
    """Return the launch_ros action that starts ``process`` (an experiment.Process)."""
    action = LifecycleNode if process.lifecycle else Node
    return action(package=process.package, executable=process.executable,
                  name=process.name, namespace=process.namespace,
                  parameters=[*process.parameter_files, dict(process.parameters)],
                  remappings=list(process.remappings), output='screen')


def end_on_exit(experiment, process, action):
    """Return an event handler: the exit of ``action`` ends the launch, with the reason."""
    def on_exit(event, context):
        if context.is_shutdown:
            return None             # the launch is ending already: this exit is its doing
        reason = experiment.exit_reason(process.name, event.returncode)
        return [LogInfo(msg=reason), EmitEvent(event=Shutdown(reason=reason))]
    return RegisterEventHandler(OnProcessExit(target_action=action, on_exit=on_exit))


def experiment_actions(context):
    """Return the actions of the experiment the launch arguments describe."""
    experiment = describe_launch({name: LaunchConfiguration(name).perform(context)
                                  for name, _, _ in launch_arguments()})
    prepare(experiment)
    actions = []
    for process in experiment.processes:
        action = node_action(process)
        actions += [end_on_exit(experiment, process, action), action]
    return actions


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=description)
         for name, default, description in launch_arguments()]
        + [OpaqueFunction(function=experiment_actions)])
