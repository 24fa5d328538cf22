# Lock-step simulation: a node under test reports that it completed a cycle.
# The simulator advances /clock past `next_due` only once the node has
# answered for it (or a wall-clock timeout has expired: a missed deadline).
# Published transient-local, so a simulator that starts later still learns
# every node's next deadline.
#
# The topic fields describe the node's wiring. DDS makes each side of a match on
# its own, so only the node knows what its endpoints have matched: before its
# first cycle it announces itself again whenever a count changes, and the
# simulator starts only once every endpoint has matched everyone it talks to
# (a reliable, volatile sample written before its writer matched a reader never
# reaches that reader).

std_msgs/Header header              # stamp: the (simulated) time of the completed cycle
string node_name                    # fully qualified node name
builtin_interfaces/Time next_due    # simulated time of the node's next cycle
string[] input_topics               # resolved names of the topics the node subscribes to
uint32[] input_matched              # per input topic: the publishers its subscription has matched
                                    # (in the announcements before the first cycle; empty after it)
string[] output_topics              # resolved names of the topics it publishes (these answers left out)
uint32[] output_matched             # per output topic: the subscriptions its publisher has matched
                                    # (as input_matched: before the first cycle only)
