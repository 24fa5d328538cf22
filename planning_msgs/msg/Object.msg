# One tracked object of the environment model. Frame: map.

uint8 CLASS_UNKNOWN=0
uint8 CLASS_CAR=1
uint8 CLASS_TRUCK=2
uint8 CLASS_BUS=3
uint8 CLASS_MOTORCYCLE=4
uint8 CLASS_BICYCLE=5
uint8 CLASS_PEDESTRIAN=6
uint8 CLASS_STATIC=7        # cones, barriers, parked obstacles

uint64 id                          # track id, stable over the object's life
uint8 object_class
geometry_msgs/Pose pose            # m, box centre; orientation is the yaw quaternion
geometry_msgs/Vector3 velocity     # m/s, map frame (x, y); z unused
geometry_msgs/Vector3 acceleration # m/s^2, map frame (x, y); z unused
geometry_msgs/Vector3 dimensions   # m, box length (x, along the heading), width (y), height (z)
float64 existence_probability      # [0, 1]
PredictedPath[] predicted_paths    # optional; empty when the object is not predicted
