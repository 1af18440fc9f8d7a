<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uwarm_lab</name>
  <version>0.1.0</version>
  <description>The lab above control and the simulator: closed-loop runs offline (the lockstep graph's loop in one process), uwarm experiment's runs and sweeps, the tuning procedure, the robustness study, and where their runs execute (dask.distributed). No ROS.</description>
  <maintainer email="uwarm@example.com">uwarm developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>uwarm_core</exec_depend>
  <exec_depend>uwarm_control</exec_depend>
  <exec_depend>uwarm_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-dask</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
