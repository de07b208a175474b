<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>truss_recording</name>
  <version>0.1.0</version>
  <description>Recording of the truss loop to MCAP: the recorder node, the MCAP layer, reader, info, recover and replay.</description>
  <maintainer email="dev@truss-fuzzy-fl.invalid">truss-fuzzy-fl developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-ruamel.yaml</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>truss_msgs</exec_depend>
  <exec_depend>truss_runtime</exec_depend>
  <!-- Imported but without a rosdep key (not packaged for Ubuntu): the Python packages
       mcap, mcap-ros2-support, rosbags. scripts/setup installs them from PyPI
       (requirements.txt, pinned in constraints.txt); on a full ROS install:
       pip install mcap mcap-ros2-support rosbags. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
