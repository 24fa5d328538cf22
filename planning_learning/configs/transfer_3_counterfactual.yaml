# Model 3 of the transfer study (transfer_3_all_sim.yaml: same data, seed and schedule) with two
# changes against what it got wrong: counterfactual frames -- in each batch a share of the frames
# in which the driver keeps moving is edited to a red light (a green one of the map turned red, or
# a stop line drawn across the route) or a stopped car ahead, with a target that stops before it
# (planning_learning.counterfactual.augment_counterfactual) -- and a reachable standstill
# (network_standstill.yaml: model 3's network ends at about 0.14 m/s where its driver stands).
# About 20 min on this 2-core machine (3 epochs, 2,412 steps). Data: hplan data expert --count 90
# --seed 1000 --expert-config planning_sim/config/expert_v1.yaml --out out/expert90, then hplan data build --from out/expert90 --out out/datasets/sim.
# Measured: 24.2 min; counterfactual tests 79.6 % / 96.3 % on the validation frames against model
# 3's 38.8 / 51.8 %, but not promoted (worse in 5 of 7 simulated validation domains and on both real
# logs; README, "Counterfactual frames as training data").
/**:
  ros__parameters:
    name: transfer-3-counterfactual
    out: out/runs/transfer_3_counterfactual
    seed: 1
    threads: 2
    network: behavior_planner_node/config/network_standstill.yaml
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
    augmentation:
      counterfactual: 0.3
    checkpoint_every: 200
    log_every: 20
