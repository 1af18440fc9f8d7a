<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uwarm_virtual</name>
  <version>0.1.0</version>
  <description>The rig's hardware minus the metal: virtual CiA 402 drives on a CAN bus and the RS232 electronics box on a pty, driven by the simulator's plant on their own clock (virtual_hw_node), and the driver's in-process virtual CANopen transport. For HIL and tests; never on the rig.</description>
  <maintainer email="uwarm@example.com">uwarm developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>uwarm_core</exec_depend>
  <exec_depend>uwarm_ros</exec_depend>
  <exec_depend>uwarm_sim</exec_depend>
  <exec_depend>uwarm_driver</exec_depend>
  <exec_depend>uwarm_msgs</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-canopen</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
