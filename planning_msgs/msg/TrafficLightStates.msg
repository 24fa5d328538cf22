# The states of all observed traffic lights at one time.

std_msgs/Header header
TrafficLightState[] lights
