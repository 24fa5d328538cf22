# FROZEN: the expert exactly as it generated the shipped model's training data (out/expert90,
# planning_learning.release.EXPERT_RUN), kept so that data and the release subset regenerate
# bit-identically: `hplan data expert --count 90 --seed 1000 --expert-config
# planning_sim/config/expert_v1.yaml --out out/expert90`. Do not edit it; the expert itself is
# expert.yaml (which adds corner cutting within the lane and a preview of lower speed limits).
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
