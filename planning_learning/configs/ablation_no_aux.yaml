# The auxiliary-task ablation: model 3 of the transfer study (every simulated domain) without
# the auxiliary tasks (agent prediction, route offset, corridor distance weights 0). About 30 min
# (3 epochs of ~51 k samples at ~80 samples/s). Data as transfer_3_all_sim.yaml.
/**:
  ros__parameters:
    name: ablation-no-aux
    out: out/runs/ablation_no_aux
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
    loss:
      agent_prediction: 0.0
      route_offset: 0.0
      corridor_distance: 0.0
