<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uwarm_driver</name>
  <version>0.1.0</version>
  <description>Driver for the pool rig's Harmonic Drive FHA-C actuators over CANopen (CiA 402, python-can + canopen) or the paper's RS232 link, behind the same topics as sim_node; arming, limits, deadlines and fault handling.</description>
  <maintainer email="uwarm@example.com">uwarm developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>uwarm_msgs</exec_depend>
  <exec_depend>uwarm_core</exec_depend>
  <exec_depend>uwarm_ros</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-canopen</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-msgpack</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
