# transfer_3_street.yaml with the route's stop lines marked (SceneEncoderParams.route_rules): at a
# junction the stop lines of the lanes side by side lie within centimetres of each other, and
# model 3 stops in green for its neighbour lane's red (most of the red-light test's failing
# paired frames). The same recipe and data, encoded with scene_encoder_route_rules.yaml; model 3's
# weights learn to read the new attribute; the same seed, so the same batches and edits.
# Measured: 1,608 steps, 10.9 min; the red-light test's paired frames 93.9 % against 91.8 % without
# the marking (transfer_3_street), its edited frames 71.4 against 75.5 %; 4 s collisions in urban
# mixed traffic 15.9 % (a queue's end approached too fast); not promoted (README, "Real streets").
# Data: hplan data expert --count 90 --seed 1000 --expert-config planning_sim/config/expert_v1.yaml
# --out out/expert90, then hplan data build --from out/expert90 --out out/datasets/sim_rr
# --encoder planning_common/config/scene_encoder_route_rules.yaml.
/**:
  ros__parameters:
    name: transfer-3-route-rules
    out: out/runs/transfer_3_route_rules
    seed: 31
    threads: 2
    network: behavior_planner_node/config/network_standstill.yaml
    init_from: models/transfer-3-all-sim/model.safetensors
    data:
      datasets: [out/datasets/sim_rr]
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
