# On the test track's main straight a car in the left lane, 30 m ahead and
# 2 m/s slower, changes into the ego's lane between x = 70 and 105 m (a
# smoothstep sampled every 5 m), then drives on at 11 m/s.
name: cut_in
description: A slower car cuts in from the left lane ahead of the ego on the main straight.
map: test_track
seed: 0
duration: 40.0
ego:
  start: {lanelet: 1001, s: 10.0}     # x = 10 m, right lane
  velocity: 13.0
  goal: {lanelet: 1007, s: 50.0}      # x = 350 m
  goal_tolerance: 2.0
agents:
  - id: 1
    type: car
    behaviour:
      kind: scripted
      path:
        points: [[40.0, 3.5], [70.0, 3.5], [75.0, 3.306], [80.0, 2.806], [85.0, 2.122], [90.0, 1.378],
                 [95.0, 0.694], [100.0, 0.194], [105.0, 0.0], [500.0, 0.0]]
      speed_profile: [{t: 0.0, v: 11.0}]
success:
  require_goal: true
  require_no_collision: true
  max_longitudinal_acceleration: 4.5
