"""Whether a stamped input may be used now: not too old, and not from the future.

Every core that judges an input by its age uses :func:`stamp_problem`, so a stale input and one
stamped ahead of the node clock are refused alike and with the same words. A stamp ahead of the
clock by more than a small tolerance is a fault, not a fresh message: a sensor clock that jumped,
a bag replayed without sim time, a node clock that went back. Treating it as fresh would keep an
input "valid" for as long as the clocks disagree, so it is refused with the reason. The tolerance
covers the honest case: under ``use_sim_time`` a message stamped at step ``t`` can arrive just
before the ``/clock`` of ``t`` does.
"""

from __future__ import annotations

import math

from planning_common.params import parameter


#: Default tolerance for stamps ahead of the node clock, s: one 10 Hz cycle of clock lag.
FUTURE_TOLERANCE = 0.1


def future_tolerance_parameter():
    """The ``future_tolerance`` field every age-checking core declares."""
    return parameter(FUTURE_TOLERANCE, unit="s", low=0.0, high=1.0,
                     description="an input stamped further ahead of the node clock than this is refused")


def stamp_problem(what: str, now: float, stamp: float, max_age: float, future_tolerance: float) -> str:
    """Why ``what`` stamped ``stamp`` cannot be used at ``now`` (s); "" when it can."""
    age = now - stamp
    if not math.isfinite(age):
        return f"{what} has no finite stamp ({stamp})"
    if age < -future_tolerance:
        return f"{what} stamped {-age:.3g} s in the future (tolerance {future_tolerance:.3g} s)"
    if age > max_age:
        return f"{what} stale ({age:.3g} s old, limit {max_age:.3g} s)"
    return ""


__all__ = ["FUTURE_TOLERANCE", "future_tolerance_parameter", "stamp_problem"]
