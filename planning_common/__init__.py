"""Shared pure-Python building blocks of the hybrid planning stack.

Geometry, trajectory and scene types, vehicle parameters, node parameter
loading, the topic/QoS interface table, Lanelet2 map access and the CAN vehicle
interface. Nothing at this level imports rclpy; ROS-facing helpers (message
conversions, QoS objects, test harness) live in ``planning_common.ros``.
"""
