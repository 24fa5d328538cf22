# trajectory_switch_node parameters (ROS layout: also usable with --params-file).
# The dynamic limits (curvature, lateral acceleration, velocity, acceleration,
# jerk, steering angle and rate) are not here: they are the `limits.validator`
# set of vehicle.yaml, which nests between the OCP and the controller.
# Ranges are checked at start (trajectory_switch_node/__init__.py and the
# dataclasses it names).
/**:
  ros__parameters:
    period: 0.1                   # s, [0.01, 1]: 10 Hz cycle
    vehicle_file: ""              # path to a vehicle.yaml; "" = planning_common/config/vehicle.yaml
    switch:
      hysteresis_cycles: 5        # cycles, [1, 1000]: good supervised cycles before returning to it
      status_max_age: 0.3         # s, [0.01, 10]: an older SupervisionStatus counts as missing
      future_tolerance: 0.1       # s, [0, 1]: a SupervisionStatus stamped further ahead of the clock too
      warn_after: 1               # cycles, [1, 1000]: consecutive cycles without the supervised plan -> WARN
      error_after: 20             # cycles, [1, 10000]: ... -> ERROR (both invalid is ERROR at once)
      require_supervision_status: true  # -: a supervised plan needs a SupervisionStatus confirming it; false: simulation only (refused without lock-step and sim time)
    validator:                    # every check: enable, is_critical (non-critical failures are only reported)
      finite: {enable: true, is_critical: true}
      min_points: {enable: true, is_critical: true, min_points: 3}            # points, [2, 10000]
      monotone_time: {enable: true, is_critical: true, min_time_step: 0.01}   # s, [1e-6, 1]
      point_spacing: {enable: true, is_critical: true, max_spacing: 5.0}      # m, [0.01, 100]
      relative_angle:             # the turn between consecutive segments (Autoware's planning_validator)
        enable: true
        is_critical: true
        max_relative_angle: 0.5   # rad, [0.01, pi]
        min_segment_length: 0.05  # m, [1e-4, 5]: shorter segments (at rest) have no direction
      geometry:                   # stored heading / curvature against the points' geometry
        enable: true
        is_critical: true
        max_heading_error: 0.1    # rad, [1e-3, pi]
        max_curvature_error: 0.05 # 1/m, [1e-4, 10]
        min_segment_length: 0.1   # m, [1e-4, 5]: shorter segments are too short for a direction
        baseline: 2.0             # m, [0.1, 20]: curvature measured over chords this long (polyline paths)
      curvature: {enable: true, is_critical: true}                            # limits.validator.curvature
      lateral: {enable: true, is_critical: true, max_lateral_jerk: 5.0}       # m/s^3, [0.1, 100]; accel from limits
      longitudinal: {enable: true, is_critical: true}                         # velocity, acceleration, jerk limits
      steering: {enable: true, is_critical: true}                             # steering angle and rate limits
      ego_deviation:
        enable: true
        is_critical: true
        max_lateral: 1.0          # m, [0.01, 20]
        max_longitudinal: 2.0     # m, [0.01, 50]
        max_yaw: 0.35             # rad, [0.01, pi]
      velocity_deviation: {enable: true, is_critical: true, max_deviation: 2.5}  # m/s, [0.01, 50]: at the ego stamp
      forward_length:             # the path ahead holds a stop from the current speed (ending at rest is exempt)
        enable: true
        is_critical: true
        deceleration: 5.0         # m/s^2, [0.5, 15]
        time_margin: 1.0          # s, [0, 10]: plus this long at the current speed
        standstill_velocity: 0.05 # m/s, [0, 1]: a last point this slow is at rest
      age:                        # also the future tolerance of the objects and lights the checks below use
        enable: true
        is_critical: true
        max_age: 0.25             # s, [0.01, 10]
        future_tolerance: 0.1     # s, [0, 1]: stamped further ahead of the node clock -> refused
      shift:                      # non-critical: switching planners legitimately shifts the plan
        enable: true
        is_critical: false
        max_shift: 1.0            # m, [0.01, 50]
        horizon: 2.0              # s, [0.1, 20]
      collision:
        enable: true
        is_critical: true
        horizon: 3.0              # s, [0.1, 10]: checked span from the first point
        time_step: 0.1            # s, [0.01, 1]
        margin: 0.2               # m, [0, 5]: ego box inflation on every side
        max_object_age: 1.0       # s, [0.01, 10]
        min_probability: 0.1      # -, [0, 1]: less likely predicted paths and objects are ignored
      stop_line:                  # lights not green on the route (planning_common/maps/stop_lines.py)
        enable: true
        is_critical: true
        max_overshoot: 0.05       # m, [0, 5]: front bumper past max(line, hardest stop) at most this far
        max_light_age: 1.0        # s, [0.01, 10]: older lights cannot confirm a line may be passed
        rule:                     # a little more lenient than the fallback's (4 m/s^2): accepts its commitments
          max_deceleration: 3.8   # m/s^2, [0.5, 10]: judges whether the ego can still stop before a line
          jerk: 2.0               # m/s^3, [0.1, 50]: how fast that braking builds up
          overrun_allowance: 1.0  # m, [0, 5]: a stop ending at most this far past the line is still a stop
          committed_speed: 0.1    # m/s, [0, 5]: crossing a line on green above this commits to it
      right_of_way:               # yield lines on the route (planning_common/maps/junctions.py); committed = stop_line.rule
        enable: true
        is_critical: true
        gap: 2.5                  # s, [0, 10]: a priority vehicle this soon at the junction entry at the crossing invalidates
        clear_time: 2.0           # s, [0, 10]: one that entered this long before the crossing is through
        max_overshoot: 0.05       # m, [0, 5]: front bumper past the yield line at most this far without a gap
        min_probability: 0.1      # -, [0, 1]: less likely objects are ignored
    rules:                        # vetoes on the supervised plan, evaluated in this order
      geofence:
        enable: false
        polygon: []               # m, flat x0, y0, x1, y1, ... (map frame), at least 3 vertices
      competence:
        enable: false
        max_speed: 20.0           # m/s, [0, 100]
      progress:                   # a learned plan that holds the ego back (stands or crawls) while the fallback would go
        enable: true
        stall_time: 3.0           # s, [0.1, 60]: this long held back before the veto (then held until it keeps up)
        window: 3.0               # s, [0.5, 10]: the plans' distances are compared over this much of their future
        min_gain: 3.0             # m, [0.1, 100]: it falls short travelling at least this much less than the fallback
        max_share: 0.75           # -, [0, 1]: ... and at most this share of the fallback's distance
        crawl_speed: 3.0          # m/s, [0, 10]: the ego at most this fast is held back (a stall or a crawl)
    events:                       # data-collection bags around each switch to the fallback
      enable: true
      folder: out/switch_events   # on a vehicle an absolute path; a relative one is relative to the working directory
      pre: 10.0                   # s, [0, 60]
      post: 9.0                   # s, [0, 60]: at least the learned planner's 8 s horizon
      min_interval: 30.0          # s, [0, 3600]: rate limit
      max_disk_mb: 512.0          # MiB, [0, 1e6]: disk budget of the folder
      queue_size: 4               # events, [1, 100]: waiting for the writer thread; more are dropped and counted
