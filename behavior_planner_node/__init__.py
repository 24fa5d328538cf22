"""behavior_planner_node: the learned planner -- network, model file, inference backends, core and ROS node."""
