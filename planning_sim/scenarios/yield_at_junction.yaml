# The ego on the test track's back straight must yield at x = 256 m to the
# crossing road from the right (right_of_way 5001). Two cars cross straight
# at 30 km/h: one from the map edge at t = 0 (at the junction after about
# 17 s, as is the ego), one appearing there at t = 4.5 s.
name: yield_at_junction
description: Yield on the test track's back straight to two cars crossing from the right.
map: test_track
seed: 0
duration: 55.0                      # s: time to wait for both cars and still reach the goal
ego:
  start: {lanelet: 1012, s: 20.0}     # x = 480 m, y = 100 m, westbound
  velocity: 12.0
  goal: {lanelet: 1014, s: 60.0}      # x = 184 m, past the junction
  goal_tolerance: 2.0
agents:
  - id: 1
    type: car
    initial: {lanelet: 1016, s: 0.0, velocity: 8.3}
    behaviour: {kind: lane_follower, route: [1016, 1017, 1018]}
  - id: 2
    type: car
    initial: {lanelet: 1016, s: 0.0, velocity: 8.3}
    behaviour:
      kind: lane_follower
      route: [1016, 1017, 1018]
      trigger: {time: 4.5, appear: true}
success:
  require_goal: true
  require_no_collision: true
  max_longitudinal_acceleration: 4.5
