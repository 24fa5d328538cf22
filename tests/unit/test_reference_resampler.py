"""The learned-unsupervised relay: the learned reference at 0.1 s with its stamp, source and
sequence number kept, and nothing -- with the reason -- for a missing, stale or unusable one."""

from __future__ import annotations

import math

import numpy as np

from planning_common.planning import Health, PlanningInput
from planning_common.resampling import straight_line_trajectory
from planning_common.trajectory import TrajectorySource
from planning_sim.reference_resampler_node import ReferenceResampler


def _reference(stamp: float):
    return straight_line_trajectory(0.0, 0.0, 0.0, 12.0, 0.5, 16, stamp=stamp,
                                    source=TrajectorySource.LEARNED_REFERENCE)


def test_the_reference_is_relayed_at_0_1_s_with_its_identity():
    reference = _reference(5.0)
    relayed = ReferenceResampler().plan(PlanningInput(now=5.05, reference=reference)).trajectory
    np.testing.assert_allclose(relayed.t, np.arange(81) * 0.1, atol=1e-9)
    np.testing.assert_allclose(relayed.x, 12.0 * relayed.t, atol=1e-9)
    assert (relayed.stamp, relayed.source, relayed.sequence_number) == (5.0, reference.source,
                                                                        reference.sequence_number)


def test_no_relay_for_a_missing_stale_or_unusable_reference():
    resampler = ReferenceResampler()
    assert "no reference" in resampler.plan(PlanningInput(now=1.0)).reason
    stale = resampler.plan(PlanningInput(now=6.0, reference=_reference(5.0)))
    assert stale.trajectory is None and stale.health == Health.ERROR and "reference stale" in stale.reason
    broken = _reference(5.0).with_points(x=np.full(17, math.nan))
    unusable = resampler.plan(PlanningInput(now=5.0, reference=broken))
    assert unusable.trajectory is None and "reference not resampled" in unusable.reason
