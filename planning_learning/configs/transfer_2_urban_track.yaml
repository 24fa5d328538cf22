# Domain-transfer study, model 2: urban and the test track without its interaction scenarios
# (lead, pedestrians). About 30 min (4 epochs of ~32 k samples at ~80 samples/s).
# Data as transfer_3_all_sim.yaml.
/**:
  ros__parameters:
    name: transfer-2-urban-track
    out: out/runs/transfer_2_urban_track
    seed: 1
    threads: 2
    network: behavior_planner_node/config/network.yaml
    data:
      datasets: [out/datasets/sim]
      domains: [sim/urban, sim/test_track/lead, sim/test_track/pedestrians]
    validation_samples: 2048
    optimisation:
      batch_size: 64
      epochs: 4
      learning_rate: 0.001
      weight_decay: 0.0001
      warmup_steps: 200
      grad_clip: 5.0
    checkpoint_every: 200
    log_every: 20
