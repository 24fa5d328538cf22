# transfer_3_light_rule.yaml (run e: its recipe, seed and data) with real tracks' beginnings, from the
# start: a fifth of the other agents begin within the history (their first 1 to 4 steps invalid, as where
# a real car comes into view), and the network holds a track's first state back over those steps
# (network_light_rule_hold.yaml). On the nuScenes validation scene run e read the encoder's zeros there as
# cars at its own rear axle and slowed from 8.5 to 3-4 m/s (ADE 8 s 9.40 m); its weights with the steps
# held: 3.71 m.
# Measured: 2,412 steps, 14.1 min; nuScenes ADE 8 s 5.56 m, AV2 2.68 m; 2 red-light crossings in the urban
# validation samples, urban ADE 8 s 2.35 m with 0.0 % 4 s collisions; red light 95.9 % (49) / 96.7 % (184 new),
# stopped vehicle 99.1 % (664) / 97.0 % (367 new); not promoted (README, "Real tracks, queues and the tests' frames").
# Data: out/datasets/sim_rs, as in transfer_3_light_rule.yaml.
/**:
  ros__parameters:
    name: transfer-3-light-rule-hold
    out: out/runs/transfer_3_light_rule_hold
    seed: 1
    threads: 2
    network: behavior_planner_node/config/network_light_rule_hold.yaml
    data:
      datasets: [out/datasets/sim_rs]
      domains: [sim/urban, sim/test_track]
    validation_samples: 2048
    optimisation:
      batch_size: 64
      epochs: 3
      learning_rate: 0.001
      weight_decay: 0.0001
      warmup_steps: 200
      grad_clip: 5.0
    loss:
      stop_target: 2.0
    augmentation:
      counterfactual: 0.3
      parked_cars: 0.3
      track_starts: 0.2
      goal_dropout: 0.5
    checkpoint_every: 200
    log_every: 20
