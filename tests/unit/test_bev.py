"""The demo's bird's-eye views: from a recording of a drive, snapshots and an animation are
written, and the learned reference is drawn as the area the ego's width sweeps along it."""

from __future__ import annotations

import numpy as np
import pytest

from planning_common.interfaces import T
from planning_common.maps import HDMap
from planning_common.recording import write_bag
from planning_common.resampling import straight_line_trajectory
from planning_common.ros.conversions import trajectory_to_msg
from planning_common.scene import EgoState, ObjectClass, ObjectList, Pose2D, TrackedObject, TrafficLightStates
from planning_common.trajectory import TrajectorySource
from planning_learning.to_bag import env_records
from planning_sim.bev import _swept, read_drive, render_drive


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    track = HDMap.load_shipped("test_track")
    route = track.plan_route(Pose2D(20.0, 0.0, 0.0), Pose2D(450.0, 0.0, 0.0)).to_route(0.0)
    times = np.arange(0.0, 4.0, 0.1)
    egos = [EgoState(t, Pose2D(30.0 + 10.0 * t, 0.0, 0.0), 10.0, 0.0, 0.0, 0.0) for t in times]
    car = lambda t: TrackedObject(3, ObjectClass.CAR, Pose2D(60.0 + 8.0 * t, 0.0, 0.0), (8.0, 0.0), (0.0, 0.0),  # noqa: E731
                                  4.5, 1.8, 1.5, 1.0)
    records = env_records(route, egos, [ObjectList(t, (car(t),)) for t in times],
                          [TrafficLightStates(t) for t in times])
    for t in times:
        for topic, source, dt in ((T.REFERENCE, TrajectorySource.LEARNED_REFERENCE, 0.5),
                                  (T.SUPERVISED, TrajectorySource.SUPERVISED, 0.1),
                                  (T.FALLBACK, TrajectorySource.FALLBACK, 0.1)):
            steps = int(round((8.0 if dt == 0.5 else 5.0) / dt))
            plan = straight_line_trajectory(30.0 + 10.0 * t, 0.0, 0.0, 10.0, dt, steps, stamp=float(t), source=source)
            records.append((topic.value, None, int(round(t * 1e9)) + 1, trajectory_to_msg(plan)))
    records.sort(key=lambda record: record[2])
    return write_bag(tmp_path_factory.mktemp("bev") / "drive", records), track


def test_a_recorded_drive_becomes_snapshots_and_an_animation(drive, tmp_path):
    bag, track = drive
    series = read_drive(bag)
    assert len(series[T.EGO_STATE].times) == 40 and len(series[T.REFERENCE].times) == 40
    written = render_drive(bag, track, tmp_path / "bev", moments=3, animation_step=1.0)
    assert [p.name for p in written["snapshots"]] == ["bev_0.png", "bev_1.png", "bev_2.png"]
    for path in [*written["snapshots"], written["animation"]]:
        assert path.stat().st_size > 1000, path
    assert written["animation"].read_bytes()[:6] in (b"GIF87a", b"GIF89a")


def test_the_reference_area_is_the_ego_width_swept_along_it():
    reference = straight_line_trajectory(0.0, 0.0, 0.0, 10.0, 0.5, 4, stamp=0.0,
                                         source=TrajectorySource.LEARNED_REFERENCE)
    area = _swept(reference, 2.0)
    assert area[:, 1].max() == pytest.approx(1.0) and area[:, 1].min() == pytest.approx(-1.0)
    assert area[:, 0].max() == pytest.approx(20.0) and np.allclose(area[0], area[-1])


def test_a_recording_without_a_drive_is_refused(tmp_path):
    bag = write_bag(tmp_path / "empty", [])
    with pytest.raises(ValueError, match="no /env/ego_state messages"):
        read_drive(bag)
