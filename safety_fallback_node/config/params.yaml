# safety_fallback_node parameters (ROS layout; loaded and range-checked at start by
# safety_fallback_node.core.load_fallback_params, which names any bad value).
# The node's own ROS parameters (map, params_file, lockstep, use_sim_time) are not here.
# Vehicle dimensions come from planning_common/config/vehicle.yaml.
/**:
  ros__parameters:
    safety_fallback:
      horizon: 5.0                # s, [1, 10]: output duration
      time_step: 0.1              # s, [0.01, 0.5]: output point spacing (51 points over 5 s)
      path_step: 0.5              # m, [0.1, 2]: velocity-profile grid
      plan_time: 5.0              # s, [1, 20]: path planned per m/s ...
      plan_margin: 20.0           # m, [0, 200]: ... or the comfortable stopping distance plus this
      speed_cap: 20.0             # m/s, [0.5, 40]: cap below the map's limits
      limit_preview: 0.0          # s, [0, 5]: a lower posted limit holds this long (at its speed) before its start
      lateral_acceleration: 2.0   # m/s^2, [0.5, 5]: curve speed sqrt(a_lat / |kappa|)
      # Where the curvature changes (a real map enters a curve within metres): speed so that the lateral
      # jerk v^3 |dkappa/ds| and the steering rate it takes stay below these (validator: 5 m/s^3, 0.75 rad/s).
      lateral_jerk: 3.5           # m/s^3, [0.5, 5]
      steering_rate: 0.5          # rad/s, [0.1, 0.75]
      curve_deceleration: 2.0     # m/s^2, [0.3, 4.5]: braking for a curve come up to too fast (comfort_deceleration elsewhere)
      max_acceleration: 1.0       # m/s^2, [0.1, 2]
      comfort_deceleration: 1.0   # m/s^2, [0.3, 3]: lights, limits, stops
      max_jerk: 2.0               # m/s^3, [0.5, 3]: inside the validator's [-4, 3]
      tracking_time: 0.5          # s, [0.1, 5]: output correction towards the profile
      max_deceleration: 4.0       # m/s^2, [1, 4.5]: hardest planned braking
      # Front bumper stops this far before a stop line. Set from the measured stopping error, not the other
      # way round: its p99 over the shipped suite with both stacks (`hplan suite` prints it; 0.003 m in
      # simulation, see the README) + the 0.1 m clearance the stack promises + a 0.05 m buffer.
      # A vehicle team replaces the simulated p99 by the one measured on its car.
      stop_line_margin: 0.15      # m, [0, 3]
      lane_change_time: 6.0       # s, [1, 15]: blend length per m/s, at least 2 vehicle lengths
      # The output starts at the ego's pose and blends its offset from the reference line out (quintic) over
      # rejoin_time per m/s, at least rejoin_length, longer until the blend adds at most rejoin_curvature.
      rejoin_time: 3.0            # s, [0.5, 10]
      rejoin_length: 8.0          # m, [1, 50]
      rejoin_curvature: 0.05      # 1/m, [0.005, 0.2]
      max_lateral_offset: 4.0     # m, [0.5, 20]: ego farther from the reference is off the route
      input_timeout: 1.0          # s, [0.05, 10]: objects / lights older than this are stale
      ego_timeout: 0.5            # s, [0.02, 5]: older ego state -> publish nothing
      future_tolerance: 0.1       # s, [0, 1]: an ego state stamped further ahead -> nothing; objects, lights -> safe stop
      objects:
        stop_gap: 4.0             # m, [0.5, 20]: front bumper to the object when stopped
        longitudinal_margin: 1.0  # m, [0, 10]
        lateral_margin: 0.5       # m, [0, 3]: each side of the swept ego box
        time_margin: 1.0          # s, [0, 5]: time-window half-width at prediction time 0 ...
        time_margin_growth: 0.2   # -, [0, 2]: ... plus this per s of prediction time
        prediction_time: 5.0      # s, [0, 10]
        sample_step: 0.1          # s, [0.02, 0.5]: object boxes checked this often (consecutive boxes overlap)
        min_probability: 0.1      # -, [0, 1]
        follow_speed: 0.5         # m/s, [0, 5]: a vehicle ahead faster than this along the path is followed
        release_cycles: 5         # cycles, [1, 100]: conflict-free cycles before releasing a stop
        release_acceleration: 0.5 # m/s^2, [0.1, 2]: rise of the speed cap after a release
      right_of_way:
        conflict_distance: 25.0   # m, [1, 100]: object this close to the junction conflicts
        junction_offset: 8.0      # m, [0, 50]: junction centre beyond the stop line
        conflict_time: 6.0        # s, [0, 15]
        all_way_dwell: 1.0        # s, [0, 10]: standstill at an all-way stop before going
        arrival_distance: 1.5     # m, [0.1, 5]
      safe_stop:
        deceleration: 2.0         # m/s^2, [0.5, 4.5]
        jerk: 2.0                 # m/s^3, [0.5, 4]
      stop_lines:                 # lights not green: planning_common/maps/stop_lines.py
        max_deceleration: 4.0     # m/s^2, [0.5, 10]: judges whether the ego can still stop before a line
        jerk: 2.0                 # m/s^3, [0.1, 50]: how fast that braking builds up (max_jerk above)
        overrun_allowance: 1.0    # m, [0, 5]: a stop ending at most this far past the line is still a stop
        committed_speed: 0.1      # m/s, [0, 5]: crossing a line on green above this commits the ego to it
      corner_cutting:             # the expert driver's line through curves (planning_sim/config/expert.yaml)
        enabled: false            # the fallback keeps to the lane's line
        target_curvature: 0.01    # 1/m, [0.001, 0.05]: tighter curves are straightened as far as the lane allows
        edge_margin: 0.5          # m, [0.1, 1]: kept between the car's side and the lane's edge (and the tracking error)
        max_offset: 0.5           # m, [0.1, 2]: farthest the line moves off the lane's line, however wide the lane
