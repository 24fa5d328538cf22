cmake_minimum_required(VERSION 3.8)
project(planning_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ActuatorCommand.msg"
  "msg/EgoState.msg"
  "msg/Object.msg"
  "msg/ObjectList.msg"
  "msg/ObjectPrediction.msg"
  "msg/PlannerExplanation.msg"
  "msg/PredictedPath.msg"
  "msg/Route.msg"
  "msg/StepAck.msg"
  "msg/SupervisionStatus.msg"
  "msg/SwitchDecision.msg"
  "msg/TrafficLightState.msg"
  "msg/TrafficLightStates.msg"
  "msg/Trajectory.msg"
  "msg/TrajectoryPoint.msg"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
