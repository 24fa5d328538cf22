"""planning_sim.metrics on hand-made runs with hand-computed answers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from planning_common.geometry import OrientedBox
from planning_common.scene import EgoState, ObjectClass, Pose2D, TrackedObject
from planning_common.vehicle import load_vehicle
from planning_sim.metrics import AgentBox, MetricsParams, RunMetrics, SuccessCriteria, crossed_stop_line

DIMENSIONS = load_vehicle().dimensions
FRONT = DIMENSIONS.rear_axle_to_front_bumper  # 3.8 m ahead of the rear axle
DT = 0.1


def ego(t: float, x: float = 0.0, v: float = 0.0, a: float = 0.0, yaw_rate: float = 0.0,
        y: float = 0.0, heading: float = 0.0) -> EgoState:
    return EgoState(stamp=t, pose=Pose2D(x, y, heading), velocity=v, acceleration=a, yaw_rate=yaw_rate,
                    steering_angle=0.0)


def car(agent_id: int, x: float, y: float = 0.0, heading: float = 0.0, velocity=(0.0, 0.0)) -> AgentBox:
    return AgentBox(agent_id, ObjectClass.CAR, OrientedBox(x, y, heading, 4.5, 1.8), velocity)


def metrics() -> RunMetrics:
    return RunMetrics(DIMENSIONS)


# --------------------------------------------------------------------------- collisions and distance


def test_three_overlapping_steps_are_one_collision_and_a_second_contact_another():
    m = metrics()
    # The ego box spans x in [-1, 3.8]; a 4.5 m car centred at 5 reaches back to 2.75 (overlap),
    # centred at 9 to 6.75 (a 2.95 m gap).
    xs = [9.0, 5.0, 5.0, 5.0, 9.0, 5.0]
    for k, x in enumerate(xs):
        m.update(ego(k * DT), [car(7, x), car(8, 30.0)], progress=0.0)
        if k == 3:
            assert len(m.collisions) == 1
    summary = m.summary()
    assert summary["collisions"] == 2
    assert [e["time"] for e in summary["collision_events"]] == pytest.approx([0.1, 0.5])
    assert {e["agent_id"] for e in summary["collision_events"]} == {7}
    assert summary["collision_events"][0]["object_class"] == "CAR"
    assert summary["min_distance"] == 0.0 and summary["min_distance_agent"] == 7


def test_collision_events_are_per_agent():
    m = metrics()
    m.update(ego(0.0), [car(1, 5.0), car(2, 2.0, y=1.0)], progress=0.0)
    m.update(ego(0.1), [car(1, 5.0), car(2, 2.0, y=1.0)], progress=0.0)
    assert [e.agent_id for e in m.collisions] == [1, 2]


def test_agent_leaving_the_list_and_returning_in_contact_is_a_new_event():
    m = metrics()
    m.update(ego(0.0), [car(1, 5.0)], progress=0.0)
    m.update(ego(0.1), [], progress=0.0)
    m.update(ego(0.2), [car(1, 5.0)], progress=0.0)
    assert len(m.collisions) == 2


def test_minimum_distance_is_box_to_box():
    m = metrics()
    for k, gap in enumerate([10.0, 4.0, 6.0]):
        m.update(ego(k * DT), [car(3, FRONT + gap + 2.25)], progress=0.0)
    assert m.summary()["min_distance"] == pytest.approx(4.0)


@pytest.mark.parametrize("ego_speed, agent, in_lane, kind, at_fault", [
    (0.0, car(1, -2.5, velocity=(3.0, 0.0)), True, "stopped_ego", False),  # it stood: never its fault
    (5.0, car(1, 5.5), True, "stopped_track", True),  # ran into a standing car
    (5.0, car(1, 5.5, velocity=(2.0, 0.0)), True, "active_front", True),  # ran into a slower one
    (5.0, car(1, -3.0, velocity=(8.0, 0.0)), True, "active_rear", False),  # hit from behind
    (5.0, car(1, 1.4, y=1.5, velocity=(5.0, 0.0)), True, "active_lateral", False),  # side swipe, ego in its lane
    (5.0, car(1, 1.4, y=1.5, velocity=(5.0, 0.0)), False, "active_lateral", True),  # ... while it changed lanes
])
def test_collisions_are_classed_as_nuplan_does_and_only_some_are_the_egos_fault(ego_speed, agent, in_lane, kind,
                                                                                 at_fault):
    m = metrics()
    m.update(ego(0.0, v=ego_speed), [agent], progress=0.0, in_lane=lambda: in_lane)
    (event,) = m.collisions
    assert (event.kind, event.at_fault) == (kind, at_fault)
    summary = m.summary()
    assert (summary["at_fault_collisions"], summary["not_at_fault_collisions"]) == (int(at_fault), int(not at_fault))
    criteria = SuccessCriteria(require_goal=False, require_no_collision=False, require_no_at_fault_collision=True)
    assert m.evaluate(criteria).success == (not at_fault)


def test_speed_above_the_limit_by_more_than_five_percent_is_counted_in_time_and_episodes():
    m = metrics()
    speeds = [10.0, 10.4, 10.6, 11.0, 10.0, 10.6, 10.6, 10.0]  # limit 10 m/s: above 10.5 at 2-3 and 5-6
    for k, v in enumerate(speeds):
        m.update(ego(k * DT, x=k, v=v), [], progress=float(k), speed_limit=10.0)
    summary = m.summary()
    assert summary["speed_limit_exceedances"] == 2
    assert summary["speed_limit_exceedance_time"] == pytest.approx(4 * DT)  # each sample above holds one step


def test_a_run_that_makes_too_little_progress_fails_min_progress():
    m = metrics()
    for k in range(5):
        m.update(ego(k * DT, x=k), [], progress=float(k))
    assert m.evaluate(SuccessCriteria(require_goal=False, min_progress=4.0)).success
    failed = m.evaluate(SuccessCriteria(require_goal=False, min_progress=4.5)).failures
    assert [(f.criterion, f.value) for f in failed] == [("min_progress", 4.0)]


# --------------------------------------------------------------------------- time to collision


def test_head_on_ttc_is_when_the_projected_boxes_first_touch():
    m = metrics()
    gap, v_ego, v_agent = 30.0, 10.0, 5.0
    tracked = TrackedObject(4, ObjectClass.CAR, Pose2D(FRONT + gap + 2.25, 0.0, math.pi), (-v_agent, 0.0),
                            (0.0, 0.0), 4.5, 1.8, 1.5, 1.0)
    oncoming = AgentBox.of(tracked)
    assert oncoming == car(4, FRONT + gap + 2.25, heading=math.pi, velocity=(-v_agent, 0.0))
    m.update(ego(0.0, v=v_ego), [oncoming], progress=0.0)
    assert m.summary()["min_ttc"] == pytest.approx(gap / (v_ego + v_agent))
    assert m.summary()["min_ttc_agent"] == 4


def test_ttc_of_a_faster_lead_vehicle_is_undefined():
    m = metrics()
    m.update(ego(0.0, v=10.0), [car(5, FRONT + 20.0 + 2.25, velocity=(12.0, 0.0))], progress=0.0)
    summary = m.summary()
    assert summary["min_ttc"] is None
    assert summary["min_distance"] == pytest.approx(20.0)


def test_ttc_is_zero_in_contact():
    m = metrics()
    m.update(ego(0.0, v=10.0), [car(6, 5.0)], progress=0.0)
    assert m.summary()["min_ttc"] == 0.0


def test_an_oncoming_car_passing_in_its_own_lane_has_no_ttc():
    # What the line-of-sight TTC got wrong (0.14 s): 3.5 m to the left, 10 m ahead, closing at 20 m/s.
    m = metrics()
    m.update(ego(0.0, v=10.0), [car(7, FRONT + 10.0 + 2.25, y=3.5, heading=math.pi, velocity=(-10.0, 0.0))],
             progress=0.0)
    assert m.summary()["min_ttc"] is None


def test_a_crossing_car_has_the_ttc_of_the_projected_boxes_meeting():
    # A car crossing from the right at 5 m/s, its centre 20 m ahead of the ego's front bumper and
    # its nose 5.5 m right of the ego's centreline; the ego at 10 m/s.
    m = metrics()
    width = DIMENSIONS.width
    centre_y = -(5.5 + 2.25)  # the car's centre, heading +y (coming from the right)
    x = FRONT + 20.0
    m.update(ego(0.0, v=10.0), [car(8, x, y=centre_y, heading=math.pi / 2, velocity=(0.0, 5.0))], progress=0.0)
    # The boxes overlap across the path once the nose has reached the ego's side, along it once the
    # ego's front has reached the car's near side (the car is 1.8 m wide along the ego's path): both from
    expected = max((abs(centre_y) - 2.25 - width / 2) / 5.0, (20.0 - 0.9) / 10.0)
    assert m.summary()["min_ttc"] == pytest.approx(math.ceil(expected / 0.1 - 1e-9) * 0.1)


@pytest.mark.parametrize("case", ["beyond_horizon", "behind", "ego_standing"])
def test_no_ttc_beyond_the_horizon_for_a_follower_or_while_the_ego_stands(case):
    m = metrics()
    agent, speed = {"beyond_horizon": (car(9, FRONT + 60.0 + 2.25, velocity=(-5.0, 0.0)), 10.0),  # 4 s away
                    "behind": (car(9, -20.0, velocity=(15.0, 0.0)), 5.0),  # closing from behind
                    "ego_standing": (car(9, FRONT + 10.0 + 2.25, velocity=(-5.0, 0.0)), 0.0)}[case]
    m.update(ego(0.0, v=speed), [agent], progress=0.0)
    assert m.summary()["min_ttc"] is None


# --------------------------------------------------------------------------- dynamics


def test_max_and_rms_of_a_known_sequence():
    m = metrics()
    accels = [1.0, -2.0, 3.0, 0.0]
    lateral = [0.5, 0.5, -1.5, 0.5]  # v * yaw_rate at v = 10
    for k, (a, lat) in enumerate(zip(accels, lateral)):
        m.update(ego(k * DT, x=k, v=10.0, a=a, yaw_rate=lat / 10.0), [], progress=float(k))
    s = m.summary()
    assert s["max_abs_longitudinal_acceleration"] == pytest.approx(3.0)
    assert s["min_longitudinal_acceleration"] == pytest.approx(-2.0)
    assert s["max_longitudinal_acceleration"] == pytest.approx(3.0)
    assert s["rms_longitudinal_acceleration"] == pytest.approx(math.sqrt((1 + 4 + 9 + 0) / 4))
    assert s["max_abs_lateral_acceleration"] == pytest.approx(1.5)
    assert s["rms_lateral_acceleration"] == pytest.approx(math.sqrt((0.25 * 3 + 2.25) / 4))
    # Jerks: (-3, 5, -3) / 0.1 and (0, -2, 2) / 0.1.
    assert s["max_abs_longitudinal_jerk"] == pytest.approx(50.0)
    assert s["rms_longitudinal_jerk"] == pytest.approx(math.sqrt((900 + 2500 + 900) / 3))
    assert s["max_abs_lateral_jerk"] == pytest.approx(20.0)
    assert s["rms_lateral_jerk"] == pytest.approx(math.sqrt((0 + 400 + 400) / 3))
    assert s["progress"] == pytest.approx(3.0)
    assert s["duration"] == pytest.approx(0.3)


@pytest.mark.parametrize("accel, yaw_rate, exceeded", [
    ([0.0, 0.2, 0.4], 0.05, []),  # gentle: jerk 2 m/s^3, yaw rate 0.05 rad/s
    ([0.0, 0.2, 2.5], 0.05, ["max_longitudinal_acceleration", "max_abs_longitudinal_jerk"]),  # 2.5 > 2.40
    ([0.0, -0.2, -0.4], 0.5, ["max_abs_lateral_acceleration"]),  # 10 m/s * 0.5 rad/s = 5 > 4.89
    ([0.0, 0.0, 0.0], 0.96, ["max_abs_lateral_acceleration", "max_abs_yaw_rate"]),  # 0.96 > 0.95 rad/s
])
def test_comfort_is_judged_against_nuplans_limits(accel, yaw_rate, exceeded):
    m = metrics()
    for k, a in enumerate(accel):
        m.update(ego(k * DT, x=k, v=10.0, a=a, yaw_rate=yaw_rate), [], progress=float(k))
    s = m.summary()
    assert s["max_abs_yaw_rate"] == pytest.approx(yaw_rate)
    assert s["comfort_exceedances"] == exceeded and s["comfortable"] == (not exceeded)


def test_hard_braking_beyond_nuplans_bound_is_uncomfortable():
    m = metrics()
    for k, (v, a) in enumerate([(10.0, -3.0), (9.6, -4.1), (9.2, -4.1)]):
        m.update(ego(k * DT, x=k, v=v, a=a), [], progress=float(k))
    assert "min_longitudinal_acceleration" in m.summary()["comfort_exceedances"]


def test_jerk_skips_samples_at_standstill():
    m = RunMetrics(DIMENSIONS, MetricsParams(standstill_speed=0.01))
    # Braking at -3 until the car stops: the body acceleration drops to 0 in one step.
    for k, (v, a) in enumerate([(0.6, -3.0), (0.3, -3.0), (0.0, 0.0), (0.0, 0.0)]):
        m.update(ego(k * DT, v=v, a=a), [], progress=0.0)
    s = m.summary()
    assert s["max_abs_longitudinal_jerk"] == pytest.approx(0.0)  # only the (0.6, 0.3) pair counts
    assert s["max_abs_longitudinal_acceleration"] == pytest.approx(3.0)


def test_time_must_increase():
    m = metrics()
    m.update(ego(1.0), [], progress=0.0)
    with pytest.raises(ValueError, match="increase"):
        m.update(ego(1.0), [], progress=0.0)
    with pytest.raises(ValueError, match="NaN"):
        m.update(ego(2.0, v=math.nan), [], progress=0.0)


# --------------------------------------------------------------------------- red light


STOP_LINE = np.array([[10.0, 2.0], [10.0, -2.0]])


def test_red_light_crossing_is_detected_exactly_when_the_bumper_crosses():
    bumper_x = [9.0, 9.6, 10.2, 10.8]
    crossed = [crossed_stop_line(STOP_LINE, (x0, 0.0), (x1, 0.0)) for x0, x1 in zip(bumper_x, bumper_x[1:])]
    assert crossed == [False, True, False]


def test_arriving_on_the_line_counts_once():
    assert crossed_stop_line(STOP_LINE, (9.5, 0.0), (10.0, 0.0))
    assert not crossed_stop_line(STOP_LINE, (10.0, 0.0), (10.5, 0.0))
    assert not crossed_stop_line(STOP_LINE, (9.0, 0.0), (9.99, 0.0))


def test_crossing_beside_the_line_or_in_reverse_order():
    assert not crossed_stop_line(STOP_LINE, (9.0, 3.0), (11.0, 3.0))  # past the line's end
    assert crossed_stop_line(STOP_LINE[::-1], (9.0, 0.0), (11.0, 0.0))  # line given right to left
    assert crossed_stop_line(STOP_LINE, (11.0, 1.9), (9.0, -1.9))  # either direction
    bent = np.array([[10.0, 2.0], [10.0, 0.0], [12.0, -2.0]])
    assert crossed_stop_line(bent, (9.8, -0.5), (11.5, -0.5))  # meets the second segment at x = 10.5


def test_front_bumper_follows_the_ego_pose():
    m = metrics()
    np.testing.assert_allclose(m.front_bumper(ego(0.0, x=1.0, y=2.0, heading=math.pi / 2)), (1.0, 2.0 + FRONT))
    # Driving the rear axle from x = 5.9 to 6.3 takes the bumper across a line at x = 10.
    before, after = m.front_bumper(ego(0.0, x=5.9)), m.front_bumper(ego(0.1, x=6.3))
    assert crossed_stop_line(STOP_LINE, before, after)


def test_red_light_flags_are_counted():
    m = metrics()
    for k in range(4):
        m.update(ego(k * DT, x=float(k)), [], progress=float(k), crossed_red_light=k == 2)
    assert m.summary()["red_light_violations"] == 1
    assert m.summary()["red_light_violation_times"] == pytest.approx([0.2])


# --------------------------------------------------------------------------- summary and success


def test_empty_and_agentless_runs_summarise_with_none_not_nan():
    assert all(v is None or v == 0 or v == [] or v is False for v in metrics().summary().values())
    m = metrics()
    m.update(ego(0.0), [], progress=0.0)
    s = m.summary()
    assert s["min_distance"] is None and s["min_ttc"] is None and s["time_to_goal"] is None
    assert s["max_abs_longitudinal_jerk"] is None  # one sample: no difference yet
    json.dumps(s, allow_nan=False)


def _run(collide: bool, goal: bool, braking: float) -> RunMetrics:
    m = metrics()
    for k in range(5):
        agents = [car(9, 5.0 if collide and k == 3 else 40.0)]
        m.update(ego(10.0 + k * DT, x=k * 1.0, v=10.0, a=braking if k == 2 else 0.0), agents,
                 progress=k * 1.0, goal_reached=goal and k >= 3, crossed_red_light=False)
    return m


def test_clean_run_succeeds_with_time_to_goal():
    m = _run(collide=False, goal=True, braking=-1.0)
    evaluation = m.evaluate(SuccessCriteria(max_longitudinal_acceleration=2.0, max_longitudinal_jerk=20.0))
    assert evaluation.success and evaluation.failures == ()
    assert m.summary()["time_to_goal"] == pytest.approx(0.3)
    json.dumps(m.summary(), allow_nan=False)


def test_failed_criteria_are_listed_with_their_values():
    m = _run(collide=True, goal=False, braking=-4.0)
    criteria = SuccessCriteria(max_longitudinal_acceleration=3.0, max_lateral_acceleration=1.0,
                               max_longitudinal_jerk=100.0)
    evaluation = m.evaluate(criteria)
    assert not evaluation.success
    failed = {f.criterion: (f.value, f.limit) for f in evaluation.failures}
    assert failed == {"require_goal": (False, True), "require_no_collision": (1, 0),
                      "max_longitudinal_acceleration": (pytest.approx(4.0), 3.0)}
    assert "got 4.0, required 3.0" in str(next(f for f in evaluation.failures
                                               if f.criterion == "max_longitudinal_acceleration"))
    # Criteria can be switched off.
    relaxed = SuccessCriteria(require_goal=False, require_no_collision=False)
    assert m.evaluate(relaxed).success


# --------------------------------------------------------------------------- standstills

from planning_common.resampling import from_kinematic_rollout  # noqa: E402
from planning_common.trajectory import TrajectorySource  # noqa: E402
from planning_sim.metrics import StandstillLog  # noqa: E402


def _braking_plan(x0: float, v0: float, stamp: float):
    """From x0 at v0, braking at 2 m/s^2 to rest at x0 + v0^2 / 4, 5 s at 0.1 s."""
    return from_kinematic_rollout(x0, 0.0, 0.0, v0, np.full(50, -2.0), np.zeros(50), 0.1, 2.8, stamp,
                                  TrajectorySource.FALLBACK)


def _at(x: float, v: float, t: float) -> EgoState:
    return EgoState(t, Pose2D(x, 0.0, 0.0), v, 0.0, 0.0, 0.0)


def test_stopping_error_is_against_the_plan_of_the_final_approach():
    log = StandstillLog()
    log.update(0.0, _at(0.0, 4.0, 0.0))
    log.plan(_braking_plan(0.0, 4.0, 0.0))  # rests at x = 4 m
    log.plan(_braking_plan(3.91, 0.6, 1.8))  # the last plan made while moving: also rests at x = 4 m
    log.plan(_braking_plan(3.9, 0.0, 1.9))  # a plan made at rest (below plan_speed): not the reference
    log.update(2.0, _at(4.13, 0.0, 2.0), stop_line=(5004, 0.3))
    for k in range(1, 20):
        log.update(2.0 + 0.1 * k, _at(4.13, 0.0, 2.0 + 0.1 * k))
    summary = log.summary()
    assert summary["max_abs_stopping_error"] == pytest.approx(0.13)  # overran its point by 0.13 m
    (stop,) = summary["standstills"]
    assert stop["planned_error"] == pytest.approx(0.13) and stop["stop_line"] == 5004 and stop["stop_line_gap"] == 0.3
    assert stop["held"] == pytest.approx(1.9) and stop["creep"] == 0.0


def test_a_creep_after_coming_to_rest_is_measured_and_a_rest_without_plan_counted():
    log = StandstillLog()
    log.update(0.0, _at(0.0, 3.0, 0.0))
    log.update(1.0, _at(2.0, 0.0, 1.0))  # no plan seen: unplanned
    log.update(1.1, _at(2.02, 0.2, 1.1))  # creeps, not a departure (0.2 < 0.5 m/s) ...
    log.update(1.2, _at(2.08, 0.0, 1.2))  # ... and rests again 0.08 m on
    log.update(1.3, _at(2.5, 3.0, 1.3))  # departs
    summary = log.summary()
    assert summary["unplanned_standstills"] == 1 and summary["max_abs_stopping_error"] is None
    assert summary["max_creep_at_standstill"] == pytest.approx(0.08)
    assert summary["standstills"][0]["held"] == 0.0  # it moved in the first step after coming to rest


def test_a_standstill_after_the_plan_went_stale_is_unplanned():
    """The switch selected nothing for 0.5 s (both candidates invalid): the controller's own stop is no plan's."""
    log = StandstillLog()
    log.update(0.0, _at(0.0, 4.0, 0.0))
    log.plan(_braking_plan(0.0, 4.0, 0.0))
    log.update(0.5, _at(1.5, 0.0, 0.5))
    assert log.summary()["unplanned_standstills"] == 1 and log.summary()["max_abs_stopping_error"] is None


def test_the_lateral_deviation_of_a_plan_from_its_reference():
    from planning_common.resampling import straight_line_trajectory
    from planning_common.trajectory import TrajectorySource
    from planning_sim.metrics import lateral_deviation

    reference = straight_line_trajectory(0.0, 0.0, 0.0, 10.0, 0.5, 16, stamp=1.0,
                                         source=TrajectorySource.LEARNED_REFERENCE)
    shifted = straight_line_trajectory(0.0, 0.3, 0.0, 10.0, 0.1, 50, stamp=1.2, source=TrajectorySource.SUPERVISED)
    deviation = lateral_deviation(reference, shifted)
    assert len(deviation) == 51 and np.allclose(deviation, 0.3)  # every point within the reference's 8 s
    late = straight_line_trajectory(0.0, 0.0, 0.0, 10.0, 0.1, 50, stamp=8.5, source=TrajectorySource.SUPERVISED)
    assert len(lateral_deviation(reference, late)) == 6  # only the points up to the reference's end (9 s)
