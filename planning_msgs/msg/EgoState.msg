# The measured ego-vehicle state. header.frame_id is "map", header.stamp the
# measurement time.

std_msgs/Header header
geometry_msgs/Pose pose   # m, rear-axle centre; orientation is the yaw quaternion
float64 velocity          # m/s, longitudinal, at the rear axle
float64 acceleration      # m/s^2, longitudinal
float64 yaw_rate          # rad/s, counter-clockwise positive
float64 steering_angle    # rad, single-track front-wheel angle, positive to the left
