"""``ros2 launch fuzzy_fl_controller experiment.launch.py``: the experiment of truss_bringup.

The launch file moved to ``truss_bringup`` (``ros2 launch truss_bringup
experiment.launch.py``); this name includes it with the same arguments.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource


def generate_launch_description():
    """The launch description of ``truss_bringup``'s experiment.launch.py."""
    path = os.path.join(get_package_share_directory('truss_bringup'), 'launch',
                        'experiment.launch.py')
    return LaunchDescription([IncludeLaunchDescription(PythonLaunchDescriptionSource(path))])
