<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>truss_studies</name>
  <version>0.1.0</version>
  <description>Offline studies and analysis of the truss loop: simulate, compare, sweeps on Dask, analysis and recheck of recorded runs.</description>
  <maintainer email="dev@truss-fuzzy-fl.invalid">truss-fuzzy-fl developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>fuzzy_fl_controller</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>truss_plant</exec_depend>
  <exec_depend>truss_recording</exec_depend>
  <exec_depend>truss_runtime</exec_depend>

  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-yaml</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
