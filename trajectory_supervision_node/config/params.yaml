# trajectory_supervision_node parameters (ROS layout; loaded and range-checked at start by
# trajectory_supervision_node.params.load_supervision_params, which names any bad value).
# Each line: value  # unit, [low, high]: meaning.  tests/unit/test_supervision_params.py keeps
# this file equal to the defaults in params.py.
# The node's own ROS parameters (map, params_file, vehicle_file, period, lockstep, use_sim_time)
# are not here. Vehicle dimensions and the OCP's bounds come from planning_common/config/vehicle.yaml.
/**:
  ros__parameters:
    trajectory_supervision:
      horizon: 5.0                      # s, [0.5, 15]: output horizon
      steps: 50                         # steps, [5, 200]: shooting intervals (dt = horizon / steps)
      reference_timeout: 0.5            # s, [0.01, 10]: a reference older than this is stale
      ego_timeout: 0.2                  # s, [0.01, 5]: an ego state older than this is stale
      objects_timeout: 1.0              # s, [0.01, 10]: objects older than this are stale
      future_tolerance: 0.1             # s, [0, 1]: an input stamped further ahead of the clock is refused
      lane_change_time: 6.0             # s, [1, 15]: lane-change blend per m/s of the route's top limit (= the fallback's)
      standstill_reference_speed: 0.05  # m/s, [0, 1]: a reference never faster than this is a standstill
      weights:
        lateral: 0.02                   # -, [0, 1000]: lateral deviation from the reference
        overspeed: 0.3                  # -, [0, 1000]: velocity above the reference
        underspeed: 0.1                 # -, [0, 1000]: velocity below the reference
        lateral_acceleration: 0.15      # -, [0, 1000]: a_n = v psi_dot
        acceleration_positive: 0.2      # -, [0, 1000]: a > 0
        acceleration_negative: 0.1      # -, [0, 1000]: a < 0
        lateral_jerk: 0.2               # -, [0, 1000]: j_n = a psi_dot + v psi_ddot
        jerk_positive: 0.1              # -, [0, 1000]: j > 0
        jerk_negative: 0.15             # -, [0, 1000]: j < 0
        steering_rate: 0.1              # -, [0, 1000]: alpha
        terminal_heading: 3.0           # -, [0, 1000]: wrap(psi_N - psi_ref)
        horizon_factor: 1.0             # -, [0.5, 1.5]: q in q_k = q^k on the tracking and acceleration terms
      scales:
        lateral: 0.5                    # m, [0.001, 100]: lateral deviation
        min_velocity: 2.78              # m/s, [0.1, 50]: velocity residual scale is max(v_ref, this)
        acceleration: 3.0               # m/s^2, [0.001, 100]: a, a_n
        jerk: 3.0                       # m/s^3, [0.001, 100]: j, j_n
        steering_rate: 0.35             # rad/s, [0.001, 10]: alpha
        heading: 1.0                    # rad, [0.001, 10]: terminal heading
      corridor:
        margin: 0.1                     # m, [0, 2]: circle edge to corridor edge
        ocp_allowance: 0.01             # m, [0, 0.2]: the OCP keeps this much more than margin (its edges are a local model, exact at the guess only); corridor slack up to it is not counted, since the independent check still holds the margin
        slack_l1: 100.0                 # 1/m, [0, 1.0e6]: exact-penalty (L1) weight
        slack_l2: 10.0                  # 1/m^2, [0, 1.0e6]: small quadratic slack weight
      obstacles:
        max_objects: 5                  # objects, [0, 30]: nearest objects ahead considered (slots of the problem)
        pairs_per_ego_circle: 4         # pairs, [1, 30]: object circles constrained against each ego circle per stage: the nearest ones on the initial guess (pre-filter)
        search_radius: 40.0             # m, [1, 500]: objects whose predicted centre stays farther from every planned position than this are left out (pre-filter)
        behind_distance: 2.0            # m, [0, 50]: objects more than this behind the rear axle now are not ahead
        longitudinal_margin: 1.0        # m, [0, 20]: added to the radii sum along the ego heading
        lateral_margin: 0.3             # m, [0, 5]: added to the radii sum across the ego heading
        time_headway: 0.5               # s, [0, 5]: longitudinal minimum grows by this times the ego speed
        min_probability: 0.1            # -, [0, 1]: objects and predicted paths less likely than this are ignored
        soft: true                      # -: soften the obstacle constraints with an exact-penalty slack
        slack_l1: 1000.0                # -, [0, 1.0e6]: L1 weight when soft
        slack_l2: 100.0                 # -, [0, 1.0e6]: L2 weight when soft
      replan:
        velocity: 2.0                   # m/s, [0, 20]: speed deviation
        longitudinal: 0.5               # m, [0, 10]: longitudinal deviation (the vehicle behind or ahead of the plan)
        lateral: 0.25                   # m, [0, 5]: lateral deviation
        heading: 0.15                   # rad, [0, 3.2]: heading deviation
        steering: 0.1                   # rad, [0, 1]: steering-angle deviation
        standstill_speed: 0.1           # m/s, [0, 2]: below this (measured and planned) the vehicle stands still
      solver:
        kind: fatrop                    # -: fatrop or ipopt, for warm starts from the previous solution
        cold_kind: ipopt                # -: fatrop or ipopt, for cold starts from the reference and the retry after a failed warm start
        jit: false                      # -: compile the problem's functions to C (cached by hash)
        jit_cache_dir: ""               # -: JIT library cache; '' = $XDG_CACHE_HOME/hplan/supervision
        max_iterations: 100             # iterations, [1, 10000]: per solve
        fatrop_max_iterations: 20       # iterations, [1, 10000]: per fatrop solve, its only wall-time bound (no per-iteration hook)
        time_budget: 0.07               # s, [0.001, 10]: real-time budget per cycle's solves; outside lock-step also their deadline
        cycle_reserve: 0.005            # s, [0, 1]: kept after the last solve for the check and the output
        lockstep_time_cap: 10.0         # s, [0.01, 60]: in lock-step simulation the solve is capped by iterations; this wall time only stops a runaway Ipopt solve; budget misses are only reported
        tolerance: 1.0e-6               # -, [1.0e-12, 0.01]: NLP convergence tolerance
        mu_init: 1.0e-4                 # -, [1.0e-12, 10]: initial barrier parameter, warm start (from the previous solution)
        bound_push: 1.0e-6              # -, [1.0e-12, 1]: initial push into the bounds, warm start
        cold_mu_init: 0.01              # -, [1.0e-12, 10]: initial barrier parameter, cold start (from the reference)
        cold_bound_push: 0.01           # -, [1.0e-12, 1]: initial push into the bounds, cold start
        slack_tolerance: 1.0e-4         # m, [0, 1]: a solution whose slack exceeds this is not a success
        check_tolerance: 1.0e-4         # -, [0, 1]: independent re-check: any group violated beyond this fails
