# The J10 west light turns yellow 2 s into the run and red at 5 s: driving on (it speeds
# up from 10 m/s towards the 50 km/h limit) the ego would reach the stop line (x = 84 m,
# 60 m ahead of its front bumper) just as the yellow ends. At the yellow's start its front
# is about 39 m from the line, and even building the braking up at 2 m/s^3 it can stop
# within about 35 m, so it must: stop with the bumper before the line, stay through the
# red, go on green at 22 s. Program (cycle 45 s): GREEN 25 s, YELLOW 3 s, RED 15 s,
# RED_YELLOW 2 s; offset 23 s puts t = 0 two seconds before the end of GREEN.
name: red_light_end_of_yellow
description: The light at J10 turns yellow as the ego approaches and would be red when it reaches the line; stop, then go on green at 22 s.
map: urban
seed: 0
duration: 45.0
ego:
  start: {lanelet: 1003, s: 10.0}     # x = 20 m, eastbound; the stop line is at x = 84 m
  velocity: 10.0
  goal: {lanelet: 1005, s: 40.0}      # x = 150 m, beyond J10
  goal_tolerance: 2.0
traffic_lights:
  - id: 5004
    offset: 23.0
    phases:
      - {state: GREEN, duration: 25.0}
      - {state: YELLOW, duration: 3.0}
      - {state: RED, duration: 15.0}
      - {state: RED_YELLOW, duration: 2.0}
success:
  require_goal: true
  require_no_red_light_violation: true
  max_longitudinal_acceleration: 4.5
