# Model 3's recipe (transfer_3_all_sim.yaml: network, seed, schedule) on the corner-cutting expert's
# data instead of expert v1's: what the new demonstrations alone do to a model. Data: hplan data
# expert --count 90 --seed 1000 --out out/expert90cc, then hplan data build --from out/expert90cc
# --out out/datasets/sim_cc (67,006 samples, the same 71/12/7 logs by seed as v1's).
# Measured (13.1 min, 2,427 steps; hplan evaluate on sim_cc's val split and the real val logs, the
# same samples as model 3): ADE 8 s urban 2.47 m / test track 1.06 m against model 3's 3.24 / 1.27
# (whose targets are v1's lines), but red-light crossings on urban 35 against 11, 8 s collisions
# on urban 2.5 % against 1.7 %, ADE 8 s AV2 4.77 m / nuScenes 26.8 m against 2.66 / 20.6, and the
# counterfactual red-light test 24.4 % against 41.5 % (stopped vehicle 60.3 % against 52.2 %).
# One seed. Worse than model 3 on the real logs and at red lights, so not proposed for promotion: with
# this recipe, the new demonstrations alone did not make a better planner.
/**:
  ros__parameters:
    name: transfer-3-corner-cutting
    out: out/runs/transfer_3_corner_cutting
    seed: 1
    threads: 2
    network: behavior_planner_node/config/network.yaml
    data:
      datasets: [out/datasets/sim_cc]
      domains: [sim/urban, sim/test_track]
    validation_samples: 2048
    optimisation:
      batch_size: 64
      epochs: 3
      learning_rate: 0.001
      weight_decay: 0.0001
      warmup_steps: 200
      grad_clip: 5.0
    checkpoint_every: 200
    log_every: 20
