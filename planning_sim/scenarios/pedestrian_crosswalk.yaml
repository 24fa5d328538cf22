# A pedestrian waits at the north kerb of crosswalk 1077 (J10 west arm,
# x = 87 m) and starts across at 1.4 m/s when the ego comes within 45 m. The
# pedestrian is in the ego's (southern) lane from about 2.5 to 5 s later,
# when the ego would be there at its 10 m/s: it has to stop.
name: pedestrian_crosswalk
description: A pedestrian crosses at the J10 west crosswalk in front of the ego.
map: urban
seed: 0
duration: 30.0
ego:
  start: {lanelet: 1003, s: 10.0}     # x = 20 m, eastbound
  velocity: 10.0
  goal: {lanelet: 1005, s: 30.0}      # x = 140 m, beyond J10
  goal_tolerance: 2.0
traffic_lights:
  - id: 5004
    phases: [{state: GREEN, duration: 60.0}]
agents:
  - id: 1
    type: pedestrian
    behaviour:
      kind: pedestrian
      crosswalk: 1077                 # walked along its centerline: north (y = 3.5) to south (y = -3.5)
      speed: 1.4
      trigger: {ego_within: 45.0}
success:
  require_goal: true
  require_no_collision: true
