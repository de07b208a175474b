"""The closed loop on a full ROS 2 install: what scripts/run_experiment starts here.

    ros2 launch fuzzy_fl_controller experiment.launch.py \
        params_file:=/path/to/paper.yaml time_mode:=lockstep periods:=40 output:=run.mcap \
        plant:=plant_node     # or driver_node (the driver template, simulated hardware)

Mirrors the process list of fuzzy_fl_controller/tools/run_experiment.py (NODES): recorder,
controller, plant, with the same handshake counts. The plant
stops stepping after ``periods`` forcing periods (0: runs until Ctrl-C). No ros2launch
exists on PyPI, so this file is installed but not run by this project's tests.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('fuzzy_fl_controller'),
                                  'config', 'paper.yaml')
    params_file = LaunchConfiguration('params_file')
    time_mode = {'time_mode': LaunchConfiguration('time_mode')}
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='ROS 2 parameter file for both nodes'),
        DeclareLaunchArgument('time_mode', default_value='lockstep',
                              description="'lockstep' or 'realtime'"),
        DeclareLaunchArgument('periods', default_value='0.0',
                              description='forcing periods to simulate (0: until Ctrl-C)'),
        DeclareLaunchArgument('output', default_value='run.mcap',
                              description='MCAP file the recorder writes (must not exist)'),
        DeclareLaunchArgument('plant', default_value='plant_node',
                              description="plant-side executable of truss_plant: 'plant_node' "
                              "or 'driver_node'"),
        Node(package='fuzzy_fl_controller', executable='recorder_node', name='mcap_recorder',
             parameters=[{'output': LaunchConfiguration('output'),
                          'run_parameters_file': params_file}],
             output='screen'),
        Node(package='fuzzy_fl_controller', executable='controller_node',
             name='fuzzy_fl_controller',
             parameters=[params_file, time_mode, {'expected_subscribers': 2}],
             output='screen'),
        Node(package='truss_plant', executable=LaunchConfiguration('plant'), name='truss_plant',
             parameters=[params_file, time_mode,
                         {'periods': LaunchConfiguration('periods'),
                          'expected_subscribers': 2}],
             output='screen'),
    ])
