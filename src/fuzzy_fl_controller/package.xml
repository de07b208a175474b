<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fuzzy_fl_controller</name>
  <version>0.1.0</version>
  <description>Fuzzy feedback-linearising controller for the truss plant (pure-Python core plus rclpy node).</description>
  <maintainer email="dev@truss-fuzzy-fl.invalid">truss-fuzzy-fl developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>truss_msgs</exec_depend>
  <exec_depend>truss_plant</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-ruamel.yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <!-- Imported but without a rosdep key (not packaged for Ubuntu; rosdep's python.yaml has
       no entry for them): the Python packages mcap, mcap-ros2-support, rosbags and
       foxglove-sdk (live_bridge). They are installed from PyPI by scripts/setup
       (requirements.txt, pinned in constraints.txt); on a full ROS install:
       pip install mcap mcap-ros2-support rosbags foxglove-sdk. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
