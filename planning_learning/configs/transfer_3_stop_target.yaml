# transfer_3_street_scratch.yaml's recipe and seed (model 3's data and schedule, counterfactual edits 30 %,
# parked cars 30 %, far goals dropped 50 %, route-marked stop lines) with a network that chooses its stop
# target (network_stop_target.yaml): a stop line or a standing agent, learned from where the expert stopped
# (loss weight w_s 2), whose distance the decoder's velocity then keeps.
# Measured: 2,412 steps, 21.3 min (about 16 alone); the counterfactual tests 93.9 % (red light, 49 frames)
# and 98.7 % (stopped vehicle, 674) on the validation frames, 12 red-light crossings in the urban
# validation samples (model 3: 5), urban ADE 8 s 2.35 m with 0.0 % 4 s collisions, AV2 2.50 m, nuScenes
# 10.18 m; not promoted (README, "A stop target the network chooses").
# Data: hplan data expert --count 90 --seed 1000 --expert-config planning_sim/config/expert_v1.yaml
# --out out/expert90, then hplan data build --from out/expert90 --out out/datasets/sim_rr
# --encoder planning_common/config/scene_encoder_route_rules.yaml.
/**:
  ros__parameters:
    name: transfer-3-stop-target
    out: out/runs/transfer_3_stop_target
    seed: 1
    threads: 2
    network: behavior_planner_node/config/network_stop_target.yaml
    data:
      datasets: [out/datasets/sim_rr]
      domains: [sim/urban, sim/test_track]
    validation_samples: 2048
    optimisation:
      batch_size: 64
      epochs: 3
      learning_rate: 0.001
      weight_decay: 0.0001
      warmup_steps: 200
      grad_clip: 5.0
    loss:
      stop_target: 2.0
    augmentation:
      counterfactual: 0.3
      parked_cars: 0.3
      goal_dropout: 0.5
    checkpoint_every: 200
    log_every: 20
