# One lap of the test track without traffic: 50 km/h on the straights,
# 30 km/h in the two 50 m turns. The goal is 10 m behind the start, so the
# route is the whole loop (1304 m); at the speed limits that takes about
# 110 s of driving, hence the 150 s duration (over the usual 60 s).
name: test_track_lap
description: One lap of the test track, no traffic, 50 km/h on the straights (1304 m, about 115 s).
map: test_track
seed: 0
duration: 150.0
ego:
  start: {lanelet: 1001, s: 20.0}     # main straight, right lane, heading east
  velocity: 0.0
  goal: {lanelet: 1001, s: 10.0}      # 10 m behind the start: after one lap
  goal_tolerance: 2.0
success:
  require_goal: true
  require_no_collision: true
  require_no_red_light_violation: true
  max_longitudinal_acceleration: 4.5
  max_lateral_acceleration: 3.0
