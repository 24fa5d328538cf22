# Run e (transfer_3_light_rule.yaml, out/runs/transfer_3_light_rule: run that first) fine-tuned for one
# epoch with streets parked full: half the frames get 1 to 30 standing cars beside the road (e: 30 % with
# 1 to 12). On the nuScenes validation scene (28 of its 32 agents parked) run e's decoder slows from 8.5
# to 3-4 m/s with the stop head choosing nothing (p_none 1.00), and 9.40 m ADE 8 s fall to 3.66 m with
# the other agents masked out. Same data, rule and loss as its parent, a lower rate.
# Measured: 804 steps, 4.8 min; nuScenes ADE 8 s 9.78 m, AV2 3.23 m: the number of parked cars was not the
# cause (README, "Real tracks, queues and the tests' frames").
# Data: out/datasets/sim_rs, as in transfer_3_light_rule.yaml.
/**:
  ros__parameters:
    name: transfer-3-light-rule-parked
    out: out/runs/transfer_3_light_rule_parked
    seed: 3
    threads: 2
    network: behavior_planner_node/config/network_light_rule.yaml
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
      parked_cars: 0.5
      parked_cars_most: 30
      goal_dropout: 0.5
    checkpoint_every: 200
    log_every: 20
