# Every change of this line of work at once, from model 3's seed (transfer_3_counterfactual.yaml's
# recipe: model 3's data, seed and schedule, counterfactual edits 30 %, a reachable standstill),
# with cars parked beside the road (30 %), far goals dropped (50 %) and the route's stop lines
# marked (scene_encoder_route_rules.yaml). About 15 min on this 2-core machine (3 epochs,
# 2,412 steps).
# Measured: 2,412 steps, 12.4 min; the red-light test 85.7 % with its paired frames (100 % of
# them), the stopped-vehicle test 84.1 %, but 29 red-light crossings in the urban validation
# samples (model 3: 5) and nuScenes ADE 8 s 9.89 m; not promoted (README, "Real streets").
# Data: hplan data expert --count 90 --seed 1000 --expert-config planning_sim/config/expert_v1.yaml
# --out out/expert90, then hplan data build --from out/expert90 --out out/datasets/sim_rr
# --encoder planning_common/config/scene_encoder_route_rules.yaml.
/**:
  ros__parameters:
    name: transfer-3-street-scratch
    out: out/runs/transfer_3_street_scratch
    seed: 1
    threads: 2
    network: behavior_planner_node/config/network_standstill.yaml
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
    augmentation:
      counterfactual: 0.3
      parked_cars: 0.3
      goal_dropout: 0.5
    checkpoint_every: 200
    log_every: 20
