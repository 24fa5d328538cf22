# Run d (transfer_3_stop_target.yaml, out/runs/transfer_3_stop_target: run that first) fine-tuned for one
# epoch with the light rule (network_light_rule.yaml) on data whose encoder keeps the route's stop lines up
# to 120 m, first among the map rows (scene_encoder_route_stops.yaml): the decoder learns to follow the
# rule's choices and the head sees the farther lines. Same augmentation as its parent, a lower rate.
# Measured: 804 steps, 5.5 min; 1 red-light crossing in the urban validation samples (run d: 12), the
# red-light test 98.0 % (49 frames) / 93.3 % (193 new), stopped vehicle 99.0 % / 95.9 %, urban ADE 8 s
# 2.36 m with 0.0 % 4 s collisions, AV2 3.12 m, nuScenes 10.57 m; not promoted (README, "The light rule").
# With the counterfactual frame choice of 942dce5: red light 98.0 % (49) / 95.1 % (184 new), stopped vehicle
# 99.4 % (664) / 97.5 % (367 new).
# Data: out/datasets/sim_rs, as in transfer_3_light_rule.yaml.
/**:
  ros__parameters:
    name: transfer-3-light-rule-ft
    out: out/runs/transfer_3_light_rule_finetune
    seed: 2
    threads: 2
    network: behavior_planner_node/config/network_light_rule.yaml
    init_from: out/runs/transfer_3_stop_target/model.safetensors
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
      goal_dropout: 0.5
    checkpoint_every: 200
    log_every: 20
