# One sample of a planned trajectory, in the frame of the enclosing Trajectory
# (map). The reference point is the rear-axle centre. Every point carries the
# full state, because the controller tracks it directly.

float64 time_from_start  # s, relative to Trajectory.header.stamp
float64 x                # m, rear-axle centre
float64 y                # m, rear-axle centre
float64 heading          # rad, yaw of the vehicle x-axis, counter-clockwise from the map x-axis
float64 velocity         # m/s, longitudinal, at the rear axle
float64 acceleration     # m/s^2, longitudinal
float64 curvature        # 1/m, path curvature, positive to the left
float64 steering_angle   # rad, single-track front-wheel angle, positive to the left
float64 s                # m, arc length along the trajectory from its first point
float64 jerk             # m/s^3, longitudinal
float64 steering_rate    # rad/s
