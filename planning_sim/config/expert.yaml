# The privileged expert driver (planning_sim.expert): what the learned planner imitates. It
# drives like a good human: faster and smoother than the safety fallback it runs beside
# (1 m/s^2, 2 m/s^2 lateral, 6 s gaps), never above the posted limits. Only what differs from
# the shipped fallback file (safety_fallback_node/config/params.yaml) is listed; everything else
# -- the stop-line rule, the object margins, rejoin -- is the fallback's, so its trajectories
# pass the validator, and keep clear of others, the same way. Measured: more lateral
# acceleration or jerk than this (3 m/s^2, 4.5 m/s^3) broke the validator's 3.5 m/s^2 and
# 5 m/s^3 at curve entries and in the Karlsruhe roundabout; smaller object margins (0.5 s)
# ran into a pedestrian stepping out (what it now anticipates: World.privileged_objects).
/**:
  ros__parameters:
    safety_fallback:
      horizon: 8.0                # s: the learned planner's 8 s reference
      # Path planned per m/s of speed: as long as the horizon, or an 8 s output accelerating beyond the
      # path's end went on straight (a curvature step, lateral jerk 18-25 m/s^3 on imported maps).
      plan_time: 8.0              # s (fallback 5)
      speed_cap: 40.0             # m/s: the map's limits decide, not a cap below them
      # Accelerating out of a slow curve entry up to a lower limit's start, the output overshot it by
      # 0.7 m/s (8 %; the world counts 5 % as speeding): a lower limit holds from 1.5 s before its start.
      limit_preview: 1.5          # s (fallback 0)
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
      objects:
        stop_gap: 3.0             # m: closer behind a stopped car than the fallback (4.0)
        release_cycles: 2         # cycles: sets off as soon as the way is clear (5)
        release_acceleration: 1.0 # m/s^2 (0.5)
      right_of_way:
        conflict_time: 4.0        # s: gap acceptance, goes when a 4 s gap allows (fallback 6 s)
      # Cuts corners within its lane: curves are entered and left over tens of metres and their apex is
      # taken towards the inside until 0.5 m are left between the car's side and the lane's edge (0.33 m
      # off a 3.5 m lane's centerline), so they turn less and are driven faster (the fallback's defaults:
      # target_curvature, edge_margin, max_offset). A 0.3 m margin gave twice the time with a corner off
      # the lanes on imported maps (4.8 s against 2.4 s without cutting; the tracking error in a curve
      # at 10 m/s adds up to 0.5 m), 0.5 m about the same (2.6 s). expert_v1.yaml, which the shipped
      # model's data came from, has no corner cutting.
      corner_cutting:
        enabled: true
