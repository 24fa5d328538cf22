"""The reference's intent towards each object: who passes the conflict point first (numpy only).

Where an object's predicted path meets the reference's path, the reference either
passes first ("go") or lets the object pass ("yield"). The OCP can have a local
optimum for each; which one the solver lands in must follow the reference, not
the initial guess. :func:`passage_order` says who reaches the place where the two
paths meet first, judged on each path by itself (a reference that stops short of
the crossing never reaches it), so the core can compare the output with the
reference and re-solve or reject an output that changed the order.
"""

from __future__ import annotations

import enum

import numpy as np


class Passage(enum.IntEnum):
    NO_CONFLICT = 0  # the paths do not meet within the horizon
    EGO_FIRST = 1
    OBJECT_FIRST = 2  # includes the ego not reaching the point within the horizon


def passage_order(path_xy: np.ndarray, path_t: np.ndarray, object_xy: np.ndarray, object_t: np.ndarray,
                  distance: float) -> Passage:
    """Who reaches the place where the object's path meets ``path`` first.

    The meeting place is the first object sample within ``distance`` (m) of any path sample; the ego
    reaches it at the first path sample that close to that object sample, the object at that sample's
    time. ``path_t`` and ``object_t`` are times (s) on one clock.
    """
    gaps = np.linalg.norm(object_xy[:, None, :] - path_xy[None, :, :], axis=2)  # (object samples, path samples)
    close = np.nonzero(np.min(gaps, axis=1) <= distance)[0]
    if close.size == 0:
        return Passage.NO_CONFLICT
    j = int(close[0])
    i = int(np.nonzero(gaps[j] <= distance)[0][0])
    return Passage.EGO_FIRST if path_t[i] < object_t[j] else Passage.OBJECT_FIRST


def changed_order(reference: Passage, output: Passage) -> bool:
    """Whether the output passes an object first where the reference does not, or the other way round."""
    return (reference is Passage.EGO_FIRST) != (output is Passage.EGO_FIRST)
