cmake_minimum_required(VERSION 3.8)
project(nv_msgs_py)

# The wire contract of the NV thermometry suite: interfaces only, no code.

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/PulseProgram.msg"
  "msg/PhotonCounts.msg"
  "msg/TemperatureEstimate.msg"
  "msg/FisherDiagnostics.msg"
  "msg/ProgramStatus.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
