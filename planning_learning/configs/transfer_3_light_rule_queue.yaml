# transfer_3_light_rule_hold.yaml (run h: run e's recipe, seed and data with held history and late track
# starts) with the queue at the light (network_light_rule_queue.yaml): a car standing in the route's lane
# before a line the light rule chose is the stop target. Of run h's 4 s collisions on the 30 new urban
# episodes that model 3 does not have, 13 of 23 were frames in which the rule chose a red line; in the five
# probed, a car stood 4-11 m before it in the ego's lane and the head's choice was that line.
# Measured: 2,412 steps, 20.2 min; no red-light crossing in the urban validation samples, urban ADE 8 s
# 2.19 m with 0.0 % 4 s collisions (test track 1.2 %); red light 98.0 % (49) / 98.4 % (184 new), stopped vehicle
# 98.6 % (664) / 95.9 % (367 new); new episodes 0.31 % 4 s collisions; AV2 2.36 m, nuScenes 7.09 m; not promoted
# (README, "Real tracks, queues and the tests' frames").
# Data: out/datasets/sim_rs, as in transfer_3_light_rule.yaml.
/**:
  ros__parameters:
    name: transfer-3-light-rule-queue
    out: out/runs/transfer_3_light_rule_queue
    seed: 1
    threads: 2
    network: behavior_planner_node/config/network_light_rule_queue.yaml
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
