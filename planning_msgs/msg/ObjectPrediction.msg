# The learned planner's auxiliary prediction for one object. Paths are
# relative to the enclosing PlannerExplanation's header.stamp.

uint64 object_id
PredictedPath[] predicted_paths
