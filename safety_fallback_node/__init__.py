"""The deterministic centerline planner and safe stop (issue 4).

``core``: the pure planner (:class:`~safety_fallback_node.core.FallbackPlanner`);
``node``: its ROS 2 node (``python -m safety_fallback_node.node``).
"""
