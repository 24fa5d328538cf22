# The route to drive, as Lanelet2 lanelets. Published transient-local
# (latched): a Route stays valid until the next one replaces it.

std_msgs/Header header        # frame_id "map"
string map_id                 # identifies the Lanelet2 map the ids refer to
int64[] lanelet_ids           # ordered, from the start lanelet to the goal lanelet
geometry_msgs/Pose goal_pose  # m, rear-axle target pose, map frame
