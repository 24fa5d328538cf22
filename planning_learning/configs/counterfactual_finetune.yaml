# The shipped model fine-tuned on counterfactual frames: each batch's frames, with a share of them
# edited to a red light or a stopped car ahead on the route and a target that stops before it
# (planning_learning.counterfactual.augment_counterfactual), beside the frames as recorded. It
# answers the open-loop counterfactual tests (hplan evaluate), which the parent passes on about half
# of their frames. Two epochs over the parent's own data at a third of its learning rate.
# Data: as transfer_3_all_sim.yaml (hplan data expert --count 90 --seed 1000
# --expert-config planning_sim/config/expert_v1.yaml --out out/expert90,
# then hplan data build --from out/expert90 --out out/datasets/sim).
# Measured: 1,608 steps, 13.8 min; counterfactual tests 67.3 % (red light) / 94.7 % (stopped vehicle)
# on the validation frames against the parent's 38.8 / 51.8 %, but not promoted (worse ADE in 3 of 7
# simulated validation domains; README, "Counterfactual frames as training data").
/**:
  ros__parameters:
    name: transfer-3-all-sim-cf
    out: out/runs/counterfactual_finetune
    seed: 21
    threads: 2
    network: behavior_planner_node/config/network.yaml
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
    checkpoint_every: 100
    log_every: 20
