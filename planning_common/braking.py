"""Braking kinematics shared by the controller, the stop-line rule and the validator (numpy-free, no map).

Kept out of ``planning_common.maps`` so that the controller, which needs no map, does not load Lanelet2.
"""

from __future__ import annotations

import math


def stopping_distance(speed: float, acceleration: float, deceleration: float, jerk: float) -> float:
    """Distance (m) to rest from ``speed`` (m/s) and ``acceleration`` (m/s^2) when the acceleration moves at
    ``jerk`` (m/s^3) to ``-deceleration`` (m/s^2, > 0) -- building the braking up, or releasing a harder
    braking -- and is then held; exact for that profile (the vehicle may come to rest during the ramp)."""
    v0, a0, target = max(speed, 0.0), acceleration, -deceleration
    rate = -jerk if a0 > target else jerk
    ramp = (target - a0) / rate  # s, >= 0
    # Comes to rest during the ramp: v0 + a0 t + rate t^2 / 2 = 0 at its first root in [0, ramp].
    discriminant = a0 * a0 - 2.0 * rate * v0
    if ramp > 0.0 and discriminant >= 0.0:
        roots = [(-a0 - math.sqrt(discriminant)) / rate, (-a0 + math.sqrt(discriminant)) / rate]
        at_rest = min((t for t in roots if 0.0 <= t <= ramp), default=None)
        if at_rest is not None:
            return v0 * at_rest + 0.5 * a0 * at_rest ** 2 + rate * at_rest ** 3 / 6.0
    d1 = v0 * ramp + 0.5 * a0 * ramp ** 2 + rate * ramp ** 3 / 6.0
    v1 = v0 + a0 * ramp + 0.5 * rate * ramp ** 2
    return d1 + v1 * v1 / (2.0 * deceleration)


__all__ = ["stopping_distance"]
