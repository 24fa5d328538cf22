# behavior_planner_node parameters (ROS layout; loaded and range-checked at start by
# behavior_planner_node.core.load_planner_params, which names any bad value).
# Each line: value  # unit, [low, high]: meaning.
# The node's own ROS parameters (map, params_file, vehicle_file, period, lockstep, use_sim_time)
# are not here. The scene is encoded with the configuration the model file records (the one it was
# trained with); scene_encoder names a file that configuration must equal (checked at start).
/**:
  ros__parameters:
    behavior_planner:
      model: ""                 # -, a model folder (model.safetensors, model.onnx) or file; "": models/transfer-3-all-sim
      scene_encoder: ""         # -, an encoder configuration file the model must have been trained with (checked); "": the model's own
      backend: onnxruntime      # -, torch | onnxruntime
      device: cpu               # -, torch: cpu, cuda, cuda:N; onnxruntime: cpu
      threads: 1                # -, [1, 64]: inference threads
      ego_timeout: 0.2          # s, [0.01, 5]: an older ego state is stale -> no reference
      input_timeout: 0.5        # s, [0.01, 10]: older objects or lights are stale -> no reference
      future_tolerance: 0.1     # s, [0, 1]: an input stamped further ahead of the node clock -> no reference
