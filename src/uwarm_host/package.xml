<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uwarm_host</name>
  <version>0.1.0</version>
  <description>The host above the driver and the controllers: driver_node with the control loop composed into its cycle (read, update, write on the driver's control thread, as ros2_control's controller manager runs them), for the hil_composed and rig_composed profiles.</description>
  <maintainer email="uwarm@example.com">uwarm developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>uwarm_msgs</exec_depend>
  <exec_depend>uwarm_core</exec_depend>
  <exec_depend>uwarm_ros</exec_depend>
  <exec_depend>uwarm_control</exec_depend>
  <exec_depend>uwarm_driver</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
