# transfer_3_light_rule_standing.yaml (run s) with a moving ego held behind the cars standing in its lane
# within 4 m (network_light_rule_hold_gap.yaml, StopTargetConfig.hold_gap): in the stack run s came 2.5 m
# behind the stopped vehicle at 1.2 m/s, nearer than the expert ever does while moving, and its head let go
# of the car. The same data, seed and recipe as run s.
# Measured: 20.8 min; urban ADE 8 s 2.45 m, 0.5 % 4 s collisions, 7 red-light crossings, counterfactual
# validation red 79.6 %, new stopped-car frames 93.2 %, real validation AV2 6.30 m, nuScenes 7.05 m: worse
# than run s on every count, so the hold gap ships as a setting on run s's weights instead
# (hplan model settings, README 'Shipping run s').
# Data: out/datasets/sim_rs, as in transfer_3_light_rule.yaml.
/**:
  ros__parameters:
    name: transfer-3-light-rule-hold-gap
    out: out/runs/transfer_3_light_rule_hold_gap
    seed: 1
    threads: 2
    network: behavior_planner_node/config/network_light_rule_hold_gap.yaml
    data:
      datasets: [out/datasets/sim_rs]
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
      track_starts: 0.2
      goal_dropout: 0.5
    checkpoint_every: 200
    log_every: 20
