# Domain-transfer study, model 3: urban, the test track, and the test track's interaction
# scenarios (traffic, mixed) -- every simulated domain. About 30 min on this 2-core machine
# (3 epochs of ~51 k samples at ~80 samples/s). Data: hplan data expert --count 90 --seed 1000
# --expert-config planning_sim/config/expert_v1.yaml --out out/expert90, then hplan data build --from out/expert90 --out out/datasets/sim.
/**:
  ros__parameters:
    name: transfer-3-all-sim
    out: out/runs/transfer_3_all_sim
    seed: 1
    threads: 2
    network: behavior_planner_node/config/network.yaml
    data:
      datasets: [out/datasets/sim]
      domains: [sim/urban, sim/test_track]
    validation_samples: 2048
    optimisation:
      batch_size: 64
      epochs: 3
      learning_rate: 0.001
      weight_decay: 0.0001
      warmup_steps: 200
      grad_clip: 5.0
    checkpoint_every: 200
    log_every: 20
