# transfer_3_light_rule_queue.yaml (run q) with a standing ego held behind the cars standing in its lane
# (network_light_rule_standing.yaml): it starts when they do. Run q's 4 s collisions on the simulated
# test track's validation logs (13 samples of test_track/mixed, 2.6 %) were all starts from standstill
# into the car standing ahead, the expert still waiting.
# Measured: 2,412 steps, 17.7 min; urban ADE 8 s 1.89 m, 0.0 % 4 s collisions (test track 0.94 m, 0.0 %), no
# red-light crossing in the urban validation samples; red light 100 % (49) / 95.7 % (184 new), stopped vehicle
# 98.8 % (664) / 96.2 % (367 new); new episodes 0.57 % 4 s collisions, 20 crossings (the fallback's 20); AV2
# 3.36 m, nuScenes 4.22 m (bar 2.09 m); the candidate to ship, not promoted yet (README, "Real tracks, queues
# and the tests' frames").
# Data: out/datasets/sim_rs, as in transfer_3_light_rule.yaml.
/**:
  ros__parameters:
    name: transfer-3-light-rule-standing
    out: out/runs/transfer_3_light_rule_standing
    seed: 1
    threads: 2
    network: behavior_planner_node/config/network_light_rule_standing.yaml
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
