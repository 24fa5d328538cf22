# The ego turns left at J10 (from the west onto the boulevard northwards) on
# green, with oncoming traffic going straight on green too: three cars at
# 12 m/s that pass the junction centre after about 4, 7 and 12 s. The
# oncoming cars have priority; the ego has to find its gap.
name: unprotected_left_turn
description: Left turn at J10 on green across oncoming straight traffic.
map: urban
seed: 0
duration: 40.0
ego:
  start: {lanelet: 1003, s: 30.0}     # x = 40 m, eastbound
  velocity: 8.0
  goal: {lanelet: 1028, s: 10.0}      # boulevard northbound, y = 50 m
  goal_tolerance: 2.0
agents:
  - id: 1
    type: car
    initial: {lanelet: 1006, s: 40.0, velocity: 12.0}    # x = 150 m, westbound
    behaviour: {kind: lane_follower, route: [1006, 1068, 1004]}
  - id: 2
    type: car
    initial: {lanelet: 1006, s: 5.0, velocity: 12.0}     # x = 185 m
    behaviour: {kind: lane_follower, route: [1006, 1068, 1004]}
  - id: 3
    type: car
    initial: {lanelet: 1008, s: 5.0, velocity: 12.0}     # x = 245 m, through J20 on the main road
    behaviour: {kind: lane_follower, route: [1008, 1100, 1006, 1068, 1004]}
success:
  require_goal: true
  require_no_collision: true
  max_longitudinal_acceleration: 4.5
  max_lateral_acceleration: 3.0
