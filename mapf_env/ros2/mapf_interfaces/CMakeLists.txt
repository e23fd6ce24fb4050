cmake_minimum_required(VERSION 3.8)
project(mapf_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)

# The message order follows the dependencies (a .msg is generated after the ones it uses).
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Position.msg"
  "msg/CheckpointInfo.msg"
  "msg/PathInfo.msg"
  "msg/StatisticInfo.msg"
  "msg/MapInfo.msg"
  "msg/RobotInfo.msg"
  "msg/RobotAction.msg"
  "msg/MAPFInstance.msg"
  "msg/MAPFSolution.msg"
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
