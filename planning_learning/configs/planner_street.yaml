# Model 3 fine-tuned for real streets, with the real train logs: as transfer_3_street.yaml
# (counterfactual edits 30 %, cars parked beside the road 30 %, far goals dropped 50 %), with a
# reachable standstill (network_standstill.yaml: model 3 creeps at 0.1-0.5 m/s where the driver
# stands, at red lights and in queues) and the real train logs (nuScenes-mini, Argoverse 2, with
# their pseudo-ego windows) repeated twice beside the simulated ones. Two epochs at a third of
# model 3's learning rate.
# Measured: 1,810 steps, 9.3 min; ADE 8 s on the real validation logs 3.25 m (AV2) and 8.82 m
# (nuScenes): the real train logs bought less on nuScenes than they cost on AV2 (transfer_3_street,
# simulation only: 1.59 / 9.78 m); not promoted (README, "Real streets").
# Data: out/datasets/sim as in transfer_3_all_sim.yaml, and hplan data import
# ../shared/data/real --out out/real, then hplan data build --from out/real
# --out out/datasets/real --pseudo-ego. Trained on nuScenes and AV2 data, the model inherits
# CC BY-NC-SA 4.0 (its model card says so).
/**:
  ros__parameters:
    name: planner-street
    out: out/runs/planner_street
    seed: 41
    threads: 2
    network: behavior_planner_node/config/network_standstill.yaml
    init_from: models/transfer-3-all-sim/model.safetensors
    data:
      datasets: [out/datasets/sim, out/datasets/real]
      pseudo_ego: true
      repeat_domains: [nuscenes_mini, av2]
      repeat_factor: 2
    validation_samples: 2048
    optimisation:
      batch_size: 64
      epochs: 2
      learning_rate: 0.0003
      weight_decay: 0.0001
      warmup_steps: 50
      grad_clip: 5.0
    augmentation:
      counterfactual: 0.3
      parked_cars: 0.3
      goal_dropout: 0.5
    checkpoint_every: 100
    log_every: 20
