# hplan retrain: fine-tuning the current model on its relabelled fallback events
# (planning_learning.retrain.RetrainParams). One epoch over the parent's own training data at a fifth
# of its learning rate, the event samples 20 times each: about 12 min on this 2-core machine.
/**:
  ros__parameters:
    learning_rate: 0.0002        # -, [1e-7, 1]: peak AdamW learning rate
    epochs: 1                    # -, [1, 100]
    warmup_steps: 50             # -, [0, 1e6]
    event_repeat: 20             # -, [1, 1000]: each event sample this many times per epoch
    real_data: [out/datasets/real]   # evaluated beside the fine-tuning's datasets (validation split)
    evaluation_stride: 0.5       # s, [0.05, 10]
    evaluation_depth: 2          # -, [1, 5]: domain depth of the judged table
    recording_stride: 2.0        # s, [0.1, 60]: between re-drive points of a recording (--recordings)
    workers: 2                   # -, [1, 256]: processes relabelling recordings
