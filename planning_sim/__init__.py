"""The closed-loop simulator: the stand-in for the car and the proving ground.

Pure cores (vehicle model, agents, lights, metrics, scenarios, lock-step
bookkeeping) and one ROS node that publishes the environment-model topics,
receives actuator commands as CAN frames and steps the world in lock-step with
the nodes under test.
"""
