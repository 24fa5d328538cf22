# The frozen expert v1 (expert_v1.yaml, without corner cutting) stopping its front bumper 1.0 m
# before a stop line, as a careful human does, instead of the stack's 0.15 m (the fallback's
# stop_line_margin, its measured stopping error): a learned planner imitating a stop 0.15 m before
# the line crosses it with any error of more than that (most red-light crossings of the models
# trained on v1: stopped 0.1-1.4 m past the line). Everything else is v1's.
/**:
  ros__parameters:
    safety_fallback:
      horizon: 8.0                # s: the learned planner's 8 s reference
      speed_cap: 40.0             # m/s: the map's limits decide, not a cap below them
      lateral_acceleration: 2.5   # m/s^2: curve speed (fallback 2.0)
      curve_deceleration: 1.0     # m/s^2: braking into a curve adds 2 v a kappa to the lateral jerk
      # The profile's v^3 |dkappa/ds| bound; its faster, harder-braking rollout overshoots it (3.5 planned
      # gave 5.3-5.7 m/s^3 in the output on the Karlsruhe map, the validator allows 5), so a lower bound.
      lateral_jerk: 2.5           # m/s^3 (fallback 3.5)
      max_acceleration: 1.5       # m/s^2 (fallback 1.0)
      # Jerk-limited, the rollout overshoots a speed it accelerates to by about a^2 / (2 j): at 2 m/s^3 that
      # took it 5 % above the limit (0.8 m/s at 50 km/h); 2.8 keeps it within (the validator allows 3).
      max_jerk: 2.8               # m/s^3 (fallback 2.0)
      comfort_deceleration: 2.0   # m/s^2: lights, limits, stops (fallback 1.0)
      stop_line_margin: 1.0       # m: front bumper before a stop line (fallback 0.15)
      objects:
        stop_gap: 3.0             # m: closer behind a stopped car than the fallback (4.0)
        release_cycles: 2         # cycles: sets off as soon as the way is clear (5)
        release_acceleration: 1.0 # m/s^2 (0.5)
      right_of_way:
        conflict_time: 4.0        # s: gap acceptance, goes when a 4 s gap allows (fallback 6 s)
      # What the expert changed after this file, as it was then (so later defaults cannot change it).
      plan_time: 5.0
      limit_preview: 0.0
      corner_cutting:
        enabled: false
