# behavior_planner_node parameters (ROS layout; loaded and range-checked at start by
# behavior_planner_node.core.load_planner_params, which names any bad value).
# Each line: value  # unit, [low, high]: meaning.
# The node's own ROS parameters (map, params_file, vehicle_file, period, lockstep, use_sim_time)
# are not here. The scene encoder's configuration is scene_encoder (by default
# planning_common/config/scene_encoder.yaml); the model must have been trained with it (checked at start).
/**:
  ros__parameters:
    behavior_planner:
      model: ""                 # -, a model folder (model.safetensors, model.onnx) or file; "": models/transfer-3-all-sim
      scene_encoder: ""         # -, the encoder configuration the model was trained with (checked); "": planning_common/config/scene_encoder.yaml
      backend: onnxruntime      # -, torch | onnxruntime
      device: cpu               # -, torch: cpu, cuda, cuda:N; onnxruntime: cpu
      threads: 1                # -, [1, 64]: inference threads
      ego_timeout: 0.2          # s, [0.01, 5]: an older ego state is stale -> no reference
      input_timeout: 0.5        # s, [0.01, 10]: older objects or lights are stale -> no reference
      future_tolerance: 0.1     # s, [0, 1]: an input stamped further ahead of the node clock -> no reference
