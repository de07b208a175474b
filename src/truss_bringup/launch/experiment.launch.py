"""The closed loop on a full ROS 2 install: what scripts/run_experiment starts here.

    ros2 launch fuzzy_fl_controller experiment.launch.py \
        params_file:=/path/to/paper.yaml time_mode:=lockstep periods:=40 output:=run.mcap \
        plant:=plant_node     # or driver_node (the driver template, simulated hardware)

Mirrors the process list of fuzzy_fl_controller/tools/run_experiment.py (NODES): recorder,
controller, plant, with the same handshake counts. With ``periods`` > 0 the plant stops
stepping after that many forcing periods and exits (``shutdown_when_done``); its exit ends
the launch (OnProcessExit -> Shutdown: the controller and the recorder get SIGINT, the
recorder finishes its file). ``periods:=0`` runs until Ctrl-C.

Plant and controller are lifecycle nodes (launch_ros ``LifecycleNode``): with
``autostart:=true`` (default) each configures and activates itself at start; with
``autostart:=false`` both wait ``unconfigured`` for ``ros2 lifecycle set <node> configure``
and ``activate``. ``namespace:=/rig_a`` moves the pair (the recorder records the default
namespace's topics; give it ``topics`` to record another). No ros2launch exists on PyPI, so
this file is installed but not run by this project's tests (checked by hand with Jazzy's
launch, ../shared/tools/ros2cli).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import LifecycleNode, Node


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('truss_bringup'),
                                  'config', 'paper.yaml')
    params_file = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    common = {'time_mode': LaunchConfiguration('time_mode'),
              'autostart': LaunchConfiguration('autostart')}
    periods = LaunchConfiguration('periods')
    plant = LifecycleNode(
        package='truss_plant', executable=LaunchConfiguration('plant'), name='truss_plant',
        namespace=namespace,
        parameters=[params_file, common,
                    {'periods': periods,
                     'shutdown_when_done': PythonExpression(['float(', periods, ') > 0']),
                     'expected_subscribers': 2}],
        output='screen')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='ROS 2 parameter file for both nodes'),
        DeclareLaunchArgument('time_mode', default_value='lockstep',
                              description="'lockstep' or 'realtime'"),
        DeclareLaunchArgument('periods', default_value='0.0',
                              description='forcing periods to simulate, then the launch ends '
                              '(0: until Ctrl-C)'),
        DeclareLaunchArgument('output', default_value='run.mcap',
                              description='MCAP file the recorder writes (must not exist)'),
        DeclareLaunchArgument('plant', default_value='plant_node',
                              description="plant-side executable of truss_plant: 'plant_node' "
                              "or 'driver_node'"),
        DeclareLaunchArgument('autostart', default_value='true',
                              description='configure and activate plant and controller at '
                              'start (false: they wait unconfigured for ros2 lifecycle set)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the plant-controller pair'),
        Node(package='fuzzy_fl_controller', executable='recorder_node', name='mcap_recorder',
             parameters=[{'output': LaunchConfiguration('output'),
                          'run_parameters_file': params_file}],
             output='screen'),
        LifecycleNode(package='fuzzy_fl_controller', executable='controller_node',
                      name='fuzzy_fl_controller', namespace=namespace,
                      parameters=[params_file, common, {'expected_subscribers': 2}],
                      output='screen'),
        plant,
        RegisterEventHandler(OnProcessExit(
            target_action=plant,
            on_exit=[LogInfo(msg='the plant exited: the run is over, shutting down'),
                     EmitEvent(event=Shutdown(reason='the plant exited'))])),
    ])
