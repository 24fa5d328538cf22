# One predicted future of an object. poses[k] is the box-centre pose at
# k * time_step after the enclosing ObjectList's header.stamp (poses[0] is the
# pose at the stamp). Frame: map.

float64 probability          # [0, 1]
float64 time_step            # s
geometry_msgs/Pose[] poses   # m; orientation is the yaw quaternion
