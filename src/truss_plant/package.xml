<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>truss_plant</name>
  <version>0.1.0</version>
  <description>The truss plant: the nondimensional model and its integrator (pure Python), the hardware adapters and the UDP rig, the plant and driver nodes, and the plant conformance check.</description>
  <maintainer email="dev@truss-fuzzy-fl.invalid">truss-fuzzy-fl developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>truss_msgs</exec_depend>
  <exec_depend>truss_runtime</exec_depend>

  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
