# transfer_3_street_scratch.yaml (the same recipe and seed) on the demonstrations of an expert that
# stands 1.0 m before a stop line instead of 0.15 m (planning_sim/config/expert_v1_line_gap.yaml: v1
# with that one change): imitating a stop 0.15 m before the line, the models trained on v1 crossed
# red lines by 0.1-1.4 m where they stopped a little late.
# Measured: 2,415 steps, 25.9 min (both test tiers ran beside it; about 12.5 min alone); the
# counterfactual tests 83.7 % (red light) / 88.6 % (stopped vehicle) on the validation frames and
# 91.9 / 90.4 % on 30 new urban episodes, but 26 red-light crossings in the urban validation
# samples (model 3: 5); nuScenes ADE 8 s 7.46 m; not promoted (README, "Real streets").
# Data: hplan data expert --count 90 --seed 1000 --expert-config planning_sim/config/expert_v1_line_gap.yaml
# --out out/expert90_gap, then hplan data build --from out/expert90_gap --out out/datasets/sim_gap_rr
# --encoder planning_common/config/scene_encoder_route_rules.yaml.
/**:
  ros__parameters:
    name: transfer-3-line-gap
    out: out/runs/transfer_3_line_gap
    seed: 1
    threads: 2
    network: behavior_planner_node/config/network_standstill.yaml
    data:
      datasets: [out/datasets/sim_gap_rr]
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
      parked_cars: 0.3
      goal_dropout: 0.5
    checkpoint_every: 200
    log_every: 20
