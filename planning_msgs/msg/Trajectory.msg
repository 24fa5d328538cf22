# A planned trajectory. header.frame_id is "map". header.stamp is the time of
# the first point, equal to the stamp of the EgoState it was planned from; its
# age is (node clock - header.stamp).

uint8 SOURCE_UNKNOWN=0            # never set by a planner; marks a default-constructed message
uint8 SOURCE_LEARNED_REFERENCE=1  # behavior_planner_node, 8 s at 0.5 s
uint8 SOURCE_SUPERVISED=2         # trajectory_supervision_node, 5 s at 0.1 s
uint8 SOURCE_FALLBACK=3           # safety_fallback_node, centerline planner
uint8 SOURCE_SAFE_STOP=4          # safety_fallback_node, controlled stop

std_msgs/Header header
uint8 source
uint64 sequence_number                # per producer, increases by one per published plan
bool initialized_from_vehicle_state   # plan started from the measured state, not the previous plan: the controller resets its integrators
TrajectoryPoint[] points
