<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uwarm_ros</name>
  <version>0.1.0</version>
  <description>ROS runtime helpers of the uwarm nodes: rclpy init and middleware environment, QoS, run_node, the control thread, diagnostics, the engagement services.</description>
  <maintainer email="uwarm@example.com">uwarm developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>uwarm_msgs</exec_depend>
  <exec_depend>uwarm_core</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
