"""behavior_planner_node: the learned planner (network now; core and node with the planner-node issue)."""
