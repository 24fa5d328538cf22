"""ROS-facing helpers: QoS objects, message conversions, node wiring.

Only node adapters, tools and tests import this subpackage; cores never do.
"""
