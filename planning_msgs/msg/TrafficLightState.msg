# The state of one traffic light, keyed by its Lanelet2 regulatory element.

uint8 UNKNOWN=0
uint8 RED=1
uint8 RED_YELLOW=2
uint8 YELLOW=3
uint8 GREEN=4
uint8 OFF=5

int64 regulatory_element_id   # Lanelet2 id of the traffic-light regulatory element
uint8 state
