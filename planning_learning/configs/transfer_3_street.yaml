# Model 3 fine-tuned for real streets: each batch's frames, with shares of them edited
# (planning_learning.counterfactual): a red light or a stopped car ahead with a target that stops
# before it (augment_counterfactual, 30 %), standing cars parked beside the road with the target
# as recorded (augment_parked_cars, 30 %: the simulated streets have none, and model 3 brakes to
# walking pace on a real street lined with parked cars), and the frames whose goal lies beyond
# any 8 s reach without it (drop_far_goals, 50 %: real logs have no goal), with a reachable
# standstill (network_standstill.yaml: model 3 creeps at 0.1-0.5 m/s where the driver stands, at
# red lights and in queues). Simulated data only: the real logs judge it. Two epochs over the
# parent's data at a third of its learning rate.
# Measured: 1,608 steps, 9.7 min; on the real validation logs ADE 8 s 1.59 m (AV2) and 9.78 m
# (nuScenes) against model 3's 2.66 and 20.60, but 4 s collisions in simulated urban traffic 1.1 %
# against 0.0 % and 11 red-light crossings against 5: not promoted (README, "Real streets").
# Data: as transfer_3_all_sim.yaml (hplan data expert --count 90 --seed 1000
# --expert-config planning_sim/config/expert_v1.yaml --out out/expert90,
# then hplan data build --from out/expert90 --out out/datasets/sim).
/**:
  ros__parameters:
    name: transfer-3-street
    out: out/runs/transfer_3_street
    seed: 31
    threads: 2
    network: behavior_planner_node/config/network_standstill.yaml
    init_from: models/transfer-3-all-sim/model.safetensors
    data:
      datasets: [out/datasets/sim]
      domains: [sim/urban, sim/test_track]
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
