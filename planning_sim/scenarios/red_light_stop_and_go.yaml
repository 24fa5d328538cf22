# The J10 west light is red as the ego approaches: its program (cycle 45 s)
# is GREEN 25 s, YELLOW 3 s, RED 15 s, RED_YELLOW 2 s, and offset 28 s puts
# t = 0 at the start of RED. So: RED 0-15 s, RED_YELLOW 15-17 s, GREEN 17-42 s.
# The ego (10 m/s, 64 m from the stop line) must stop, then go on green.
name: red_light_stop_and_go
description: A red light at J10 as the ego approaches; stop, then go when it turns green at 17 s.
map: urban
seed: 0
duration: 40.0
ego:
  start: {lanelet: 1003, s: 10.0}     # x = 20 m, eastbound; the stop line is at x = 84 m
  velocity: 10.0
  goal: {lanelet: 1005, s: 40.0}      # x = 150 m, beyond J10
  goal_tolerance: 2.0
traffic_lights:
  - id: 5004
    offset: 28.0
    phases:
      - {state: GREEN, duration: 25.0}
      - {state: YELLOW, duration: 3.0}
      - {state: RED, duration: 15.0}
      - {state: RED_YELLOW, duration: 2.0}
success:
  require_goal: true
  require_no_red_light_violation: true
  max_longitudinal_acceleration: 4.5
