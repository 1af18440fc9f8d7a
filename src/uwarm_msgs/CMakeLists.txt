cmake_minimum_required(VERSION 3.16)
project(uwarm_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/JointTorqueCommand.msg"
  "msg/JointReference.msg"
  "msg/AdrcState.msg"
  "msg/SimGroundTruth.msg"
  "msg/ActuatorStatus.msg"
  "msg/Engagement.msg"
  "msg/ReferenceState.msg"
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
