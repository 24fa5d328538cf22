# What the learned planner looked at when it proposed a reference trajectory.
# header.stamp equals the explained Trajectory's header.stamp.

std_msgs/Header header
uint64 reference_sequence_number    # Trajectory.sequence_number of the explained reference

# Attention weights, one per scene element, in [0, 1].
uint64[] agent_ids
float64[] agent_attention
int64[] map_element_ids             # Lanelet2 ids (lanelets, regulatory elements)
float64[] map_element_attention

# Auxiliary outputs of the network.
ObjectPrediction[] object_predictions

# Map grounding per reference step after its first point; element k belongs to time
# (k + 1) * grounding_time_step after header.stamp (the reference's point k + 1).
float64 grounding_time_step         # s
float64[] lateral_offset_to_route   # m, signed, positive to the left of the route's reference line
float64[] distance_to_corridor      # m, signed distance to the nearest corridor bound, positive inside
