"""The trajectory supervision (issue 5): the learned reference made drivable and collision-free, or a failure.

``core``: the pure supervisor (:class:`~trajectory_supervision_node.core.TrajectorySupervisor`) on the
OCP of ``ocp``, re-checked by ``checker``; ``markers``: its RViz markers;
``node``: its ROS 2 node (``python -m trajectory_supervision_node.node``).
"""
