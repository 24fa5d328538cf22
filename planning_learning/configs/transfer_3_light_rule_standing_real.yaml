# Run s (transfer_3_light_rule_standing.yaml) fine-tuned with the real train logs beside the simulated
# ones: nuScenes-mini and Argoverse 2 with their pseudo-ego windows (other cars' windows as the ego),
# repeated 4 times. Run s keeps 8.4 m/s for 2 s on the nuScenes validation scene and then slows to 4.4
# where the driver keeps 7.7 m/s; given a goal beyond reach it accelerates to 13 m/s, the simulated
# expert's speed on a 50 km/h street. How fast a real driver goes down a street lined with parked
# cars is what only the real logs show. One epoch at a third of run s's learning rate.
# Measured: 1,006 steps, 8.5 min; real validation ADE 8 s AV2 2.87 m, nuScenes 5.55 m (run s: 3.36 / 4.22):
# on the nuScenes scene it now slows to 3.0 m/s at 8 s, and with the other agents masked it is 3.61 m
# -- the real train logs taught it to slow among the parked and queued cars. Not promoted; the
# simulated figures were not measured (README, "Shipping run s").
# Data: out/datasets/sim_rs as in transfer_3_light_rule.yaml, and hplan data import ../shared/data/real
# --out out/real, then hplan data build --from out/real --out out/datasets/real_rs --pseudo-ego
# --encoder planning_common/config/scene_encoder_route_stops.yaml. Trained on nuScenes and AV2 data,
# the model inherits CC BY-NC-SA 4.0 (its model card says so).
/**:
  ros__parameters:
    name: transfer-3-light-rule-standing-real
    out: out/runs/transfer_3_light_rule_standing_real
    seed: 51
    threads: 2
    network: behavior_planner_node/config/network_light_rule_standing.yaml
    init_from: out/runs/transfer_3_light_rule_standing/model.safetensors
    data:
      datasets: [out/datasets/sim_rs, out/datasets/real_rs]
      pseudo_ego: true
      repeat_domains: [nuscenes_mini, av2]
      repeat_factor: 4
    validation_samples: 2048
    optimisation:
      batch_size: 64
      epochs: 1
      learning_rate: 0.0003
      weight_decay: 0.0001
      warmup_steps: 50
      grad_clip: 5.0
    loss:
      stop_target: 2.0
    augmentation:
      counterfactual: 0.3
      parked_cars: 0.3
      track_starts: 0.2
      goal_dropout: 0.5
    checkpoint_every: 100
    log_every: 20
