# Domain-transfer study, model 1: simulated urban driving only. About 30 min on this 2-core
# machine (8 epochs of ~17 k samples at ~80 samples/s). Data as transfer_3_all_sim.yaml.
/**:
  ros__parameters:
    name: transfer-1-urban
    out: out/runs/transfer_1_urban
    seed: 1
    threads: 2
    network: behavior_planner_node/config/network.yaml
    data:
      datasets: [out/datasets/sim]
      domains: [sim/urban]
    validation_samples: 2048
    optimisation:
      batch_size: 64
      epochs: 8
      learning_rate: 0.001
      weight_decay: 0.0001
      warmup_steps: 200
      grad_clip: 5.0
    checkpoint_every: 200
    log_every: 20
