<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uwarm_tools</name>
  <version>0.1.0</version>
  <description>The uwarm front door: the uwarm command (launch profiles, run executables), the MCAP recorder in the rosbag2 layout, and run reports.</description>
  <maintainer email="uwarm@example.com">uwarm developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>uwarm_msgs</exec_depend>
  <exec_depend>uwarm_core</exec_depend>
  <exec_depend>uwarm_ros</exec_depend>
  <exec_depend>uwarm_sim</exec_depend>
  <exec_depend>uwarm_control</exec_depend>
  <exec_depend>uwarm_driver</exec_depend>
  <exec_depend>uwarm_virtual</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
