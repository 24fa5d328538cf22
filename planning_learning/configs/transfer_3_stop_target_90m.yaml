# transfer_3_stop_target.yaml (same recipe, seed and network) on data encoded with a 90 m radius
# (scene_encoder_route_rules_90m.yaml) instead of 60 m: 5 of the stop-target model's 12 urban crossings
# faced a line the 60 m encoder left out.
# Measured: 2,412 steps, 17.4 min; the red-light test 100 % (49 frames) / 92.9 % (198 new), stopped vehicle
# 96.4 % / 94.3 %, 11 urban crossings (run d: 12), but test-track collisions 2.1 % and AV2 6.43 m; not promoted.
# Data: hplan data build --from out/expert90 --out out/datasets/sim_rr90
# --encoder planning_common/config/scene_encoder_route_rules_90m.yaml (out/expert90 as in transfer_3_stop_target.yaml).
/**:
  ros__parameters:
    name: transfer-3-stop-target-90m
    out: out/runs/transfer_3_stop_target_90m
    seed: 1
    threads: 2
    network: behavior_planner_node/config/network_stop_target.yaml
    data:
      datasets: [out/datasets/sim_rr90]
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
      goal_dropout: 0.5
    checkpoint_every: 200
    log_every: 20
