# network_light_rule_hold_gap.yaml with a yellow light judged as the stop-line rule judges it: 4 m/s^2 built up
# at 2 m/s^3 from the ego's acceleration (StopTargetConfig.yellow_jerk; network.py, "Light rule"). Measured
# before it: run s in the stack (red_light_end_of_yellow) chose the yellow line for 3 cycles while still
# accelerating, let it go once 2 m/s^2 at once no longer sufficed, and crossed just after red.
# network_light_rule_hold_gap.yaml: network_light_rule_standing.yaml with a moving ego held behind the cars
# standing in its lane within 4 m of its front bumper as well (network.py, "Light rule"; StopTargetConfig.hold_gap): the expert stops
# 3 m behind a standing car and never comes nearer while moving, so the head has nothing to go by there.
# Measured before it: run s in the stack (stopped_vehicle), 2.5 m behind the stopped car at 1.2 m/s, chose
# no target and asked for 3.9 m/s through the car; the supervision stopped, and the switch fell back for
# 5 cycles (88.5 % supervised, the bar is 90 %). Needs an encoder with route_rules.
/**:
  ros__parameters:
    d_model: 128              # -, token width [8, 1024]
    heads: 4                  # -, attention heads, dividing d_model [1, 32]
    encoder_layers: 3         # -, fusion transformer blocks [1, 16]
    feedforward: 256          # -, fusion feed-forward width [8, 8192]
    dropout: 0.1              # -, while training [0, 0.9]
    steps: 16                 # -, trajectory steps [1, 100]
    step: 0.5                 # s, between steps [0.05, 2]  -> 8 s
    agent_prediction_steps: 6 # -, auxiliary agent prediction steps (3 s) [1, 100]
    standstill_margin: 1.0    # m/s, [0, 5]: the velocity range starts this far below its low end, clamped there
    limits:                   # the decoder's tanh ranges: inside vehicle.yaml's validator limits (checked)
      velocity: [0.0, 20.8]           # m/s, the OCP's velocity range
      curvature: 0.2                  # 1/m, the OCP's curvature limit
      lateral_acceleration: 3.0       # m/s^2, the OCP's lateral acceleration limit
    stop_target:
      enabled: true
      front: 3.8              # m, rear axle to front bumper: vehicle.yaml's (at least that, checked)
      line_margin: 0.3        # m kept before a chosen stop line [0, 5]
      vehicle_gap: 1.5        # m kept behind a chosen standing agent's rear [0, 20]
      standing_speed: 1.0     # m/s: slower agents may be chosen [0, 5]
      braking: 3.0            # m/s^2, the envelope's deceleration below a chosen target [0.5, 10]
      light_rule: true        # -, the road rules choose a light that says stop
      red_braking: 6.0        # m/s^2, a red or red-yellow line is chosen while stopping takes at most this [0.5, 10]
      yellow_braking: 4.0     # m/s^2, a yellow line while stopping takes at most this: the stop-line rule's max_deceleration [0.5, 10]
      yellow_jerk: 2.0        # m/s^3, [0, 50]: built up at this from the ego's acceleration, as the stop-line rule (0: at once)
      stop_behind_queue: true # -, the cars standing in the route's lane before a chosen line are chosen too
      hold_behind_standing: true # -, a standing ego keeps behind the cars standing in the route's lane ahead
      hold_gap: 4.0           # m, [0, 20]: a moving ego also keeps behind those nearer than this (0: a standing ego only)
    hold_history: true        # -, steps before a track began hold its first valid state
