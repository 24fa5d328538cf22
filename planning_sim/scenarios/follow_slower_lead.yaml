# A lead car at 30 km/h, 25 m ahead in the ego's lane along row 1 (one lane
# each way, solid centre line): the ego must follow it. Row 1 crosses J01 and
# J21 on the main road (right of way) and J11 at a light programmed green.
name: follow_slower_lead
description: Follow a lead car driving 30 km/h in the ego's lane along urban row 1.
map: urban
seed: 0
duration: 45.0
ego:
  start: {lanelet: 1009, s: 5.0}      # x = -45 m, y = 98.25 m, eastbound
  velocity: 8.3
  goal: {lanelet: 1015, s: 20.0}      # x = 230 m
  goal_tolerance: 2.0
traffic_lights:
  - id: 5009                          # J11 west approach
    phases: [{state: GREEN, duration: 60.0}]
agents:
  - id: 1
    type: car
    initial: {lanelet: 1009, s: 30.0, velocity: 8.3}   # x = -20 m
    behaviour:
      kind: lane_follower
      route: [1009, 1053, 1011, 1081, 1013, 1109, 1015]
      driver: {v0: 8.3}
success:
  require_goal: true
  require_no_collision: true
  max_longitudinal_acceleration: 4.5
