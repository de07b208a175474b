"""``ros2 launch fuzzy_fl_controller experiment.launch.py``: the experiment of truss_bringup.

The experiment's launch file lives in ``truss_bringup`` (``ros2 launch truss_bringup
experiment.launch.py``); this name includes it and takes the same arguments.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource


def generate_launch_description():
    """Return a launch description that includes ``truss_bringup``'s experiment.launch.py."""
    path = os.path.join(get_package_share_directory('truss_bringup'), 'launch',
                        'experiment.launch.py')
    return LaunchDescription([IncludeLaunchDescription(PythonLaunchDescriptionSource(path))])
