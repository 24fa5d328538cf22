# The demo drive. The ego starts in the left (passing) lane of the main
# straight, which ends at the east turn, so the route needs a lane change to
# the right. It takes the east turn, yields on the back straight to a
# challenger coming from the right on the crossing road (right of way), lets
# it turn onto the loop ahead (crossing_right_turn), follows it through the
# west turn and stops on the main straight.
#
# Timing: the challenger appears at the crossing road's map edge, 144 m from
# the junction, when the ego leaves the east turn (its box centre within
# 15 m of (495, 100), on its route; a wider radius would reach across the
# loop's interior to the main straight). At 30 km/h it reaches the junction
# after about 17 s, about when the ego does, 240 m on at 50 km/h. Two turns at 30 km/h and the 500 m back
# straight make about 95 s of driving, hence the 120 s duration.
name: test_track_demo
description: Lane change, east turn, yield to a challenger from the right, follow it through the west turn.
map: test_track
seed: 0
duration: 120.0
ego:
  start: {lanelet: 1008, s: 60.0}     # left lane at x = 360 m, heading east
  velocity: 13.0
  goal: {lanelet: 1001, s: 30.0}      # main straight after the west turn
  goal_tolerance: 2.0
agents:
  - id: 1
    type: car
    initial: {lanelet: 1016, s: 0.0, velocity: 8.3}   # crossing road, map edge, heading south
    behaviour:
      kind: lane_follower
      route: [1016, 1019, 1014, 1015, 1001, 1003]     # right onto the back straight, then round the loop
      trigger: {ego_within: 15.0, point: [495.0, 100.0], appear: true}
success:
  require_goal: true
  require_no_collision: true
  max_longitudinal_acceleration: 4.5
  max_lateral_acceleration: 3.0
