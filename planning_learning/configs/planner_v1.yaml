# The candidate for the shipped model: every simulated domain and the real train logs, the
# small real set (nuScenes-mini, Argoverse 2; with their pseudo-ego windows) repeated 4 times
# per epoch beside 51,483 simulated samples, and the 11,158 frames in which the driver brakes or
# faces a red light on its route twice (75,557 per epoch). 95.1 min of training on this 2-core
# machine (7 epochs of 1,180 steps); run it with --max-minutes across sessions, it resumes.
# Measured: not promoted over transfer_3_all_sim (worse in 6 of 7 simulated validation domains
# and on the AV2 log; README, "The candidate planner-v1").
# Data: out/datasets/sim as in transfer_3_all_sim.yaml, and hplan data import
# ../shared/data/real --out out/real, then hplan data build --from out/real
# --out out/datasets/real --pseudo-ego. Trained on nuScenes and AV2 data, the model inherits
# CC BY-NC-SA 4.0 (its model card says so).
/**:
  ros__parameters:
    name: planner-v1
    out: out/runs/planner_v1
    seed: 7
    threads: 2
    network: behavior_planner_node/config/network.yaml
    data:
      datasets: [out/datasets/sim, out/datasets/real]
      pseudo_ego: true
      repeat_domains: [nuscenes_mini, av2]
      repeat_factor: 4
      repeat_braking: 2
    validation_samples: 2048
    optimisation:
      batch_size: 64
      epochs: 7
      learning_rate: 0.001
      weight_decay: 0.0001
      warmup_steps: 300
      grad_clip: 5.0
    checkpoint_every: 200
    log_every: 20
