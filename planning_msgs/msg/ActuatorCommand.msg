# The controller's command to the by-wire interface, mirrored on ROS. The same
# values go out as CAN frames.

uint8 MODE_OFF=0
uint8 MODE_ACTIVE=1
uint8 MODE_CONTROLLED_STOP=2   # input rejected: decelerating to standstill, steering held

std_msgs/Header header
uint8 mode
float64 steering_angle    # rad, single-track front-wheel angle, positive to the left
float64 steering_rate     # rad/s
float64 acceleration      # m/s^2
float64 jerk              # m/s^3
float64 target_velocity   # m/s

# Which plan this command follows (the trace from a command back to the trajectory, and through its
# stamp to the EgoState it was planned from): the selected trajectory's stamp, producer and sequence
# number. A command that follows no plan (a controlled stop) has selected_stamp 0 and source UNKNOWN.
builtin_interfaces/Time selected_stamp
uint8 selected_source             # a Trajectory.SOURCE_* value
uint64 selected_sequence_number
