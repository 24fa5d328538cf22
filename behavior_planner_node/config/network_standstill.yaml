# The learned planner's network with a reachable standstill (NetworkConfig.standstill_margin):
# network.yaml's shape and limits, the velocity's tanh range starting 1 m/s below its low end and
# clamped there. network.yaml stays as it is: the models of the transfer study were trained with it.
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
