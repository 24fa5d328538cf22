# All tracked objects at one time. header.frame_id is "map"; predictions are
# relative to header.stamp.

std_msgs/Header header
Object[] objects
