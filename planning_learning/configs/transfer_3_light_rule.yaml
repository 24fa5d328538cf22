# transfer_3_stop_target.yaml's recipe and seed with the light rule (network_light_rule.yaml: a red or
# stoppable yellow route line is the stop target by rule) on data whose encoder keeps the route's stop
# lines up to 120 m, first among the map rows (scene_encoder_route_stops.yaml).
# Measured: 2,412 steps (resumed once from its checkpoint); the red-light test 95.9 % (49 frames) / 97.4 %
# (193 new), stopped vehicle 99.1 % (672) / 94.1 % (410 new), 3 red-light crossings in the urban validation
# samples (a light that turns red within the horizon), urban ADE 8 s 2.54 m with 0.0 % 4 s collisions, AV2
# 2.74 m, nuScenes 9.40 m; not promoted (README, "The light rule"). With the counterfactual frame choice of
# 942dce5 (no route line ahead that says stop): red light 95.9 % (49) / 99.5 % (184 new), stopped vehicle
# 99.1 % (664) / 97.5 % (367 new).
# Data: hplan data build --from out/expert90 --out out/datasets/sim_rs
# --encoder planning_common/config/scene_encoder_route_stops.yaml (out/expert90 as in transfer_3_stop_target.yaml).
/**:
  ros__parameters:
    name: transfer-3-light-rule
    out: out/runs/transfer_3_light_rule
    seed: 1
    threads: 2
    network: behavior_planner_node/config/network_light_rule.yaml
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
      goal_dropout: 0.5
    checkpoint_every: 200
    log_every: 20
