# Run e (transfer_3_light_rule.yaml, out/runs/transfer_3_light_rule: run that first) fine-tuned for one
# epoch with real tracks' beginnings: a fifth of the other agents begin within the history (their first
# 1 to 4 steps invalid, as where a real car comes into view), and the network holds a track's first state
# back over those steps (network_light_rule_hold.yaml). On the nuScenes validation scene run e read the
# encoder's zeros there as cars at its own rear axle and slowed from 8.5 to 3-4 m/s (ADE 8 s 9.40 m); the
# same weights with the steps held: 3.71 m. Same data, rule and loss as its parent, a lower rate.
# Measured: 804 steps, 4.7 min; nuScenes ADE 8 s 3.80 m, AV2 3.24 m (the parent with the steps held and no
# training: 3.71 / 2.48 m); not promoted (README, "Real tracks, queues and the tests' frames").
# Data: out/datasets/sim_rs, as in transfer_3_light_rule.yaml.
/**:
  ros__parameters:
    name: transfer-3-light-rule-tracks
    out: out/runs/transfer_3_light_rule_tracks
    seed: 4
    threads: 2
    network: behavior_planner_node/config/network_light_rule_hold.yaml
    init_from: out/runs/transfer_3_light_rule/model.safetensors
    data:
      datasets: [out/datasets/sim_rs]
      domains: [sim/urban, sim/test_track]
    validation_samples: 2048
    optimisation:
      batch_size: 64
      epochs: 1
      learning_rate: 0.0003
      weight_decay: 0.0001
      warmup_steps: 50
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
