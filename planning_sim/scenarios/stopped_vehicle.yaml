# A car stands in the ego's lane (x = 70 m, its rear at 67.75 m) on a street
# with a solid centre line, so the ego cannot pass. The goal is where the
# ego's rear axle stands when it stops 4 m behind the car (rear axle
# 67.75 - 4 - 3.8 = 60 m), with a 4 m tolerance: stopping with a gap of about
# 0 to 8 m reaches it, stopping far short does not, and not stopping is a
# collision. The run ends when the ego stands at the goal.
name: stopped_vehicle
description: A stopped car in the ego's lane; stop behind it (goal just behind the car).
map: urban
seed: 0
duration: 30.0
ego:
  start: {lanelet: 1003, s: 5.0}      # x = 15 m, eastbound
  velocity: 10.0
  goal: {lanelet: 1003, s: 50.0}      # x = 60 m
  goal_tolerance: 4.0
agents:
  - id: 1
    type: car
    initial: {lanelet: 1003, s: 60.0}   # x = 70 m
    behaviour:
      kind: scripted
      path: {lanelets: [1003]}
      speed_profile: [{s: 0.0, v: 0.0}]  # zero speed everywhere: parked
success:
  require_goal: true
  require_no_collision: true
