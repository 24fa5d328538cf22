# Row 0 of the urban grid from west to east across three junctions of three
# kinds: J00 (all-way stop: the ego must stop), J10 (signalised; its light is
# programmed green for the whole run) and J20 (priority: the ego is on the
# main road). No other traffic.
name: urban_lane_following
description: Urban lane following across an all-way stop, a green light and a priority junction, no traffic.
map: urban
seed: 0
duration: 50.0
ego:
  start: {lanelet: 1001, s: 5.0}      # x = -45 m, eastbound
  velocity: 8.0
  goal: {lanelet: 1007, s: 25.0}      # x = 235 m, past J20
  goal_tolerance: 2.0
traffic_lights:
  - id: 5004                          # J10 west approach
    phases: [{state: GREEN, duration: 60.0}]
success:
  require_goal: true
  max_longitudinal_acceleration: 4.5
  max_lateral_acceleration: 3.0
