# Lock-step simulation: a node under test reports that it completed a cycle.
# The simulator advances /clock past `next_due` only once the node has
# answered for it (or a wall-clock timeout has expired: a missed deadline).
# Published transient-local, so a simulator that starts later still learns
# every node's next deadline.

std_msgs/Header header              # stamp: the (simulated) time of the completed cycle
string node_name                    # fully qualified node name
builtin_interfaces/Time next_due    # simulated time of the node's next cycle
string[] input_topics               # resolved names of the topics the node subscribes to: the simulator
                                    # starts only once its publishers have matched every one of them
