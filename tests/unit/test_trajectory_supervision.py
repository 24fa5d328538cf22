"""trajectory_supervision_node.core on the test track: feasible references are reproduced, kinked and
over-limit ones come out smooth and inside every bound, objects are passed with clearance or stopped
for, bad inputs are rejected without a solve, infeasible scenes fail cleanly, the warm start follows
the bi-level rule, and the yield-or-go intent of the reference survives perturbed initial guesses.

Every step runs with ``lockstep=True``: the wall-clock budget then only sets
``realtime_budget_exceeded`` and never fails a solve, so nothing here depends on machine load.
The supervisor (about 1.5 s to build) is built once per solver kind and module; a test that needs
the first-call behaviour clears its warm-start state with :func:`fresh`.
"""

from __future__ import annotations

import dataclasses
import inspect
import math

import numpy as np
import pytest

from planning_common.maps import HDMap
from planning_common.scene import EgoState, ObjectClass, ObjectList, Pose2D, TrackedObject
from planning_common.trajectory import POINT_FIELDS, Trajectory, TrajectorySource
from planning_common.vehicle import load_vehicle
from trajectory_supervision_node.checker import check_trajectory
from planning_common.planning import PlanningInput
from trajectory_supervision_node.core import Initialization, TrajectorySupervisor, onto_bounds
from trajectory_supervision_node.ocp import IV, IX
from trajectory_supervision_node.params import SolverKind, load_supervision_params

EAST = 0.0
VEHICLE = load_vehicle()
DIMS = VEHICLE.dimensions
LIMITS = VEHICLE.limits.ocp
FRONT = DIMS.rear_axle_to_front_bumper  # 3.8 m
PARAMS = load_supervision_params()
TOL = 1e-4  # the core's check and slack tolerance
N_OUT = PARAMS.steps + 1

#: The shipped setting (fatrop warm starts, Ipopt cold starts) everyday; Ipopt alone, for parity, in the slow tier.
KINDS = [SolverKind.fatrop, pytest.param(SolverKind.ipopt, marks=pytest.mark.long)]


# --------------------------------------------------------------------------- fixtures and helpers


@pytest.fixture(scope="module")
def track() -> HDMap:
    return HDMap.load_shipped("test_track")


@pytest.fixture(scope="module")
def straight_route(track):
    return track.plan_route(Pose2D(10.0, 0.0, EAST), Pose2D(450.0, 0.0, EAST)).to_route(0.0)


@pytest.fixture(scope="module")
def curve_route(track):
    return track.plan_route(Pose2D(300.0, 0.0, EAST), Pose2D(400.0, 100.0, math.pi)).to_route(0.0)


@pytest.fixture(scope="module")
def supervisors(track):
    """One supervisor per solver kind, built on first use: ``fatrop`` is the shipped setting (fatrop for
    warm starts, Ipopt for cold starts and retries), ``ipopt`` uses Ipopt for both."""
    built: dict[SolverKind, TrajectorySupervisor] = {}

    def get(kind: SolverKind = PARAMS.solver.kind) -> TrajectorySupervisor:
        if kind not in built:
            cold = PARAMS.solver.cold_kind if kind is PARAMS.solver.kind else kind
            params = dataclasses.replace(PARAMS, solver=dataclasses.replace(PARAMS.solver, kind=kind, cold_kind=cold))
            built[kind] = TrajectorySupervisor(track, params, VEHICLE)
        return built[kind]

    return get


def fresh(sup: TrajectorySupervisor) -> TrajectorySupervisor:
    """Forget the warm start (previous plan) and the last corridor position, as a new supervisor would."""
    sup.forget()
    return sup


def reference(t, x, y, heading, velocity, acceleration=None, curvature=None, stamp=0.0) -> Trajectory:
    """A reference with the remaining columns derived consistently (s, steering, jerk, steering rate)."""
    t = np.asarray(t, dtype=float)
    n = len(t)
    acceleration = np.zeros(n) if acceleration is None else np.broadcast_to(acceleration, (n,)).astype(float)
    curvature = np.zeros(n) if curvature is None else np.broadcast_to(curvature, (n,)).astype(float)
    steering = np.arctan(curvature * DIMS.wheelbase)
    s = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))
    jerk = np.gradient(acceleration, t) if n > 1 else np.zeros(n)
    rate = np.gradient(steering, t) if n > 1 else np.zeros(n)
    cols = dict(t=t, x=x, y=y, heading=np.broadcast_to(heading, (n,)), velocity=np.broadcast_to(velocity, (n,)),
                acceleration=acceleration, curvature=curvature, steering_angle=steering, s=s, jerk=jerk,
                steering_rate=rate)
    return Trajectory.from_points(np.column_stack([np.asarray(cols[k], dtype=float) for k in POINT_FIELDS]),
                                  stamp=stamp, source=TrajectorySource.LEARNED_REFERENCE)


def straight_reference(x0, v0, *, a=0.0, horizon=5.0, dt=0.1, y=0.0, stamp=0.0) -> Trajectory:
    t = np.arange(round(horizon / dt) + 1) * dt
    v = np.maximum(v0 + a * t, 0.0)
    s = v0 * t + 0.5 * a * t ** 2 if a >= 0 or v0 + a * t[-1] >= 0 else np.minimum(
        v0 * t + 0.5 * a * t ** 2, v0 ** 2 / (-2 * a))
    acc = np.where(v > 0.0, a, 0.0)
    return reference(t, x0 + s, np.full_like(t, y), 0.0, v, acc, stamp=stamp)


def ego_at(x, y=0.0, heading=EAST, v=10.0, a=0.0, steering=0.0, stamp=0.0) -> EgoState:
    return EgoState(stamp, Pose2D(x, y, heading), v, a, 0.0, steering)


def car(object_id, x, y, heading=EAST, velocity=(0.0, 0.0)) -> TrackedObject:
    return TrackedObject(object_id, ObjectClass.CAR, Pose2D(x, y, heading), velocity, (0.0, 0.0), 4.5, 1.8, 1.5, 1.0)


def step(sup, ref, ego, route, objects=(), now=None):
    now = ego.stamp if now is None else now
    return sup.plan(PlanningInput(now=now, reference=ref, ego=ego, objects=ObjectList(now, tuple(objects)),
                                  route=route, lockstep=True))


def project(ref: Trajectory, xs, ys):
    """Signed lateral error and reference velocity at the foot point of each (x, y) on the reference polyline."""
    px, py = np.asarray(ref.x), np.asarray(ref.y)
    ax, ay = px[:-1], py[:-1]
    dx, dy = np.diff(px), np.diff(py)
    length_sq = np.maximum(dx ** 2 + dy ** 2, 1e-12)
    lateral, velocity = [], []
    for x, y in zip(xs, ys):
        f = np.clip(((x - ax) * dx + (y - ay) * dy) / length_sq, 0.0, 1.0)
        fx, fy = ax + f * dx, ay + f * dy
        d = np.hypot(x - fx, y - fy)
        i = int(np.argmin(d))
        seg_len = math.sqrt(length_sq[i])
        lateral.append((-(x - ax[i]) * dy[i] + (y - ay[i]) * dx[i]) / seg_len)
        velocity.append(ref.velocity[i] + f[i] * (ref.velocity[i + 1] - ref.velocity[i]))
    return np.asarray(lateral), np.asarray(velocity)


def check(sup, result, objects=()):
    """The independent checker on the output, as the core runs it."""
    return check_trajectory(result.trajectory, vehicle=VEHICLE, params=sup.params, corridor=sup.route_tracker.corridor,
                            objects=ObjectList(result.trajectory.stamp, tuple(objects)), first_point=1)


def assert_drivable(sup, result, objects=()):
    """Success, every constraint group within the tolerance, jerk and steering rate within the OCP bounds."""
    assert result.report.success, result.report.reason
    tr = result.trajectory
    assert tr is not None and tr.source is TrajectorySource.SUPERVISED
    report = check(sup, result, objects)
    bad = {g: v for g, v in report.max_violation.items() if v > TOL}
    assert not bad, bad
    assert np.all((tr.jerk >= LIMITS.jerk[0] - TOL) & (tr.jerk <= LIMITS.jerk[1] + TOL))
    assert np.all(np.abs(tr.steering_rate) <= LIMITS.steering_rate[1] + TOL)
    assert np.all(np.abs(tr.velocity ** 2 * tr.curvature) <= LIMITS.lateral_acceleration[1] + TOL)
    return report


def next_ego(result, stamp) -> EgoState:
    """Open loop: the output's state at its second point (0.1 s)."""
    tr = result.trajectory
    return EgoState(stamp, Pose2D(float(tr.x[1]), float(tr.y[1]), float(tr.heading[1])), float(tr.velocity[1]),
                    float(tr.acceleration[1]), float(tr.velocity[1] * tr.curvature[1]), float(tr.steering_angle[1]))


def curve_reference(track, curve_route, s0, v, horizon=5.0, dt=0.1, stamp=0.0) -> Trajectory:
    """Constant-speed reference along the curve route's centreline from arc length s0."""
    corridor = track.corridor(curve_route.lanelet_ids)
    t = np.arange(round(horizon / dt) + 1) * dt
    p = corridor.at(s0 + v * t)
    return reference(t, np.asarray(p.x), np.asarray(p.y), np.unwrap(np.asarray(p.heading)), v,
                     curvature=np.asarray(p.curvature), stamp=stamp)


# --------------------------------------------------------------------------- 1. feasible references


FEASIBLE = {
    "const_10mps_8s_at_0.5s": dict(v0=10.0, a=0.0, horizon=8.0, dt=0.5),
    "const_10mps_5s_at_0.1s": dict(v0=10.0, a=0.0, horizon=5.0, dt=0.1),
    "accel_0.5_from_8mps": dict(v0=8.0, a=0.5, horizon=5.0, dt=0.1),
}


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("case", list(FEASIBLE))
def test_feasible_reference_is_reproduced(supervisors, straight_route, kind, case):
    sup = fresh(supervisors(kind))
    spec = FEASIBLE[case]
    ref = straight_reference(100.0, spec["v0"], a=spec["a"], horizon=spec["horizon"], dt=spec["dt"])
    result = step(sup, ref, ego_at(100.0, v=spec["v0"], a=spec["a"]), straight_route)  # on the reference
    assert_drivable(sup, result)
    tr, report = result.trajectory, result.report
    assert report.initialization is Initialization.VEHICLE_STATE
    assert tr.initialized_from_vehicle_state
    assert report.iterations > 0 and report.reason == ""
    assert len(tr) == N_OUT and np.allclose(np.diff(tr.t), 0.1) and tr.t[0] == 0.0
    assert report.output_sequence_number == tr.sequence_number > 0
    lateral, v_ref = project(ref, tr.x, tr.y)
    assert np.max(np.abs(lateral)) < 0.05
    assert np.max(np.abs(tr.velocity - v_ref)) < 0.1
    # it also moves along: the output ends where the reference is after 5 s
    assert abs(tr.x[-1] - np.interp(5.0, ref.t, ref.x)) < 0.5


# --------------------------------------------------------------------------- 2. undrivable references


def test_kinked_reference_comes_out_smooth(supervisors, straight_route):
    sup = fresh(supervisors())
    t = np.arange(51) * 0.1
    kink = 2.5
    heading = np.where(t < kink, 0.0, 0.3)
    along = 10.0 * np.minimum(t, kink)
    after = 10.0 * np.maximum(t - kink, 0.0)
    x = 100.0 + along + after * math.cos(0.3)
    y = after * math.sin(0.3)  # leaves the lane: the corridor must hold the output back
    ref = reference(t, x, y, heading, 10.0)
    assert np.max(np.abs(np.diff(ref.heading))) == pytest.approx(0.3)
    result = step(sup, ref, ego_at(100.0), straight_route)
    assert_drivable(sup, result)
    tr = result.trajectory
    # smooth: no heading jump anywhere near the reference's 0.3 rad step
    assert np.max(np.abs(np.diff(tr.heading))) < 0.05
    # it does follow the kink's direction (to the left), within the lane
    assert tr.y[-1] > 0.1
    assert np.max(tr.y) < 1.75


def test_sideways_step_reference_comes_out_smooth(supervisors, straight_route):
    sup = fresh(supervisors())
    t = np.arange(51) * 0.1
    y = np.where(t < 1.0, 0.0, 1.0)  # a 1 m jump sideways after 10 m
    ref = reference(t, 100.0 + 10.0 * t, y, 0.0, 10.0)
    result = step(sup, ref, ego_at(100.0), straight_route)
    assert_drivable(sup, result)
    tr = result.trajectory
    assert np.max(np.abs(np.diff(tr.y))) < 0.2  # no jump
    assert tr.y[-1] > 0.3  # moved towards the offset reference


def test_over_limit_arc_slows_down(track, supervisors, curve_route):
    sup = fresh(supervisors())
    v = 15.0  # v^2 kappa = 4.5 m/s^2 on the 50 m curve, limit 3
    s0 = 170.0  # 30 m before the curve (it starts at s = 200 m, x = 500 m)
    ref = curve_reference(track, curve_route, s0, v)
    kappa_ref = np.asarray(ref.curvature)
    assert np.max(v ** 2 * np.abs(kappa_ref)) > 4.4
    start = track.corridor(curve_route.lanelet_ids).at(np.array([s0]))
    ego = ego_at(float(start.x[0]), float(start.y[0]), float(start.heading[0]), v=v)
    result = step(sup, ref, ego, curve_route)
    if not result.report.success:  # a clean failure is acceptable, a broken one is not
        assert result.trajectory is None and result.report.reason
        pytest.fail(f"supervisor failed instead of slowing down: {result.report.reason}")
    assert_drivable(sup, result)
    tr = result.trajectory
    _, v_ref = project(ref, tr.x, tr.y)
    in_curve = np.abs(tr.curvature) > 0.015
    assert in_curve.sum() >= 5
    # slower than the reference where it curves (the lane's width lets it cut the curve a little,
    # so the speed may exceed sqrt(3 / 0.02) = 12.2 m/s, but never the lateral-acceleration bound)
    assert np.all(tr.velocity[in_curve] < v_ref[in_curve] - 1.0)
    assert np.max(np.abs(tr.velocity ** 2 * tr.curvature)) > 2.5  # it does use the curve's budget
    lateral, _ = project(ref, tr.x, tr.y)
    assert np.max(np.abs(lateral)) < 1.0


# --------------------------------------------------------------------------- 3. a stopped car ahead


def car_distance_ok(tr, obstacle: TrackedObject) -> tuple[bool, bool]:
    """(passed with the car behind at the end, stopped -- or at the horizon's end able to stop at the
    OCP's strongest braking -- with the front bumper behind the car's rear)."""
    car_rear = obstacle.pose.x - obstacle.length / 2
    braking = -LIMITS.acceleration[0]
    stopping_distance = tr.velocity[-1] ** 2 / (2.0 * braking)
    stopped = np.all(tr.x + FRONT < car_rear) and tr.x[-1] + FRONT + stopping_distance < car_rear
    passed = tr.x[-1] - DIMS.rear_axle_to_rear_bumper > obstacle.pose.x + obstacle.length / 2
    return passed, stopped


@pytest.mark.parametrize("kind,gap", [
    (SolverKind.ipopt, 40.0),
    (SolverKind.ipopt, 60.0),
    pytest.param(SolverKind.fatrop, 40.0, marks=pytest.mark.long),
    pytest.param(SolverKind.fatrop, 60.0, marks=pytest.mark.long),
])
def test_stopped_car_is_stopped_for_over_cycles(supervisors, straight_route, kind, gap):
    sup = fresh(supervisors(kind))
    obstacle = car(7, 100.0 + gap, 0.0)
    ego, now = ego_at(100.0), 0.0
    clearance = []
    for cycle in range(6):
        ref = straight_reference(ego.pose.x, 10.0, stamp=now)  # drives straight through the car
        result = step(sup, ref, ego, straight_route, [obstacle], now=now)
        report = assert_drivable(sup, result, [obstacle])
        assert report.max_violation["obstacles"] <= TOL
        tr = result.trajectory
        passed, stopped = car_distance_ok(tr, obstacle)
        # the 5 s horizon reaches the car only from 40 m: then it must stop before it
        if gap <= 40.0 + 1e-9 or tr.x[-1] + FRONT > obstacle.pose.x - obstacle.length / 2:
            assert passed or stopped, (tr.x[-1], tr.velocity[-1])
        assert np.all(tr.x + FRONT < obstacle.pose.x - obstacle.length / 2)  # never into the car
        clearance.append(obstacle.pose.x - obstacle.length / 2 - np.max(tr.x + FRONT))
        if cycle >= 1:
            assert result.report.initialization is Initialization.PREVIOUS_PLAN
        now = round(now + 0.1, 9)
        ego = next_ego(result, now)
    assert min(clearance) > 1.0


# --------------------------------------------------------------------------- 4. bad inputs, standstill


def _nan_reference(ref):
    x = np.array(ref.x)
    x[10] = np.nan
    return dataclasses.replace(ref, x=x)


def _backwards(ref):
    t = np.array(ref.t)
    t[20], t[21] = t[21], t[20]
    return dataclasses.replace(ref, t=t)


def _one_point(ref):
    return Trajectory.from_points(ref.points()[:1], stamp=ref.stamp, source=ref.source)


BAD_INPUTS = {
    "nan_reference": (lambda i: dataclasses.replace(i, reference=_nan_reference(i.reference)), "NaN"),
    "one_point_reference": (lambda i: dataclasses.replace(i, reference=_one_point(i.reference)), "1 point"),
    "time_backwards": (lambda i: dataclasses.replace(i, reference=_backwards(i.reference)), "backwards"),
    "stale_reference": (lambda i: dataclasses.replace(i, reference=dataclasses.replace(i.reference, stamp=i.now - 0.6)),
                        "reference stale"),
    "stale_ego": (lambda i: dataclasses.replace(i, ego=dataclasses.replace(i.ego, stamp=i.now - PARAMS.ego_timeout
                                                                           - 0.05)), "ego state stale"),
    "missing_reference": (lambda i: dataclasses.replace(i, reference=None), "no reference"),
    "missing_ego": (lambda i: dataclasses.replace(i, ego=None), "no ego state"),
    "missing_objects": (lambda i: dataclasses.replace(i, objects=None), "no objects"),
    "missing_route": (lambda i: dataclasses.replace(i, route=None), "no route"),
    "stale_objects": (lambda i: dataclasses.replace(i, objects=ObjectList(i.now - 1.5, ())), "objects stale"),
    "future_reference": (lambda i: dataclasses.replace(i, reference=dataclasses.replace(
        i.reference, stamp=i.now + 1.05 * PARAMS.future_tolerance)), "reference stamped"),
    "future_ego": (lambda i: dataclasses.replace(i, ego=dataclasses.replace(
        i.ego, stamp=i.now + 1.05 * PARAMS.future_tolerance)), "ego state stamped"),
    "future_objects": (lambda i: dataclasses.replace(i, objects=ObjectList(i.now + 1.05 * PARAMS.future_tolerance,
                                                                           ())), "objects stamped"),
    "nan_ego": (lambda i: dataclasses.replace(i, ego=dataclasses.replace(i.ego, velocity=float("nan"))), "NaN"),
    # Finite but absurd (the fuzz test found fatrop looping for ever on one reference point at 1e308 m/s).
    "implausible_reference": (lambda i: dataclasses.replace(i, reference=i.reference.with_points(
        velocity=np.where(np.arange(len(i.reference)) == 8, 1e308, i.reference.velocity))),
        "reference implausible: velocity 1e+308 at point 8"),
    "implausible_ego": (lambda i: dataclasses.replace(i, ego=dataclasses.replace(i.ego, velocity=1e308)),
                        "ego state implausible"),
    "implausible_objects": (lambda i: dataclasses.replace(i, objects=ObjectList(i.now, (car(3, 1e300, 0.0),))),
                            "object 3 implausible"),
}


def test_outside_lockstep_an_ipopt_solve_stops_at_the_deadline_and_no_retry_follows(track, straight_route):
    """A budget far below one solve: Ipopt is stopped by the deadline check within its first iterations,
    and the cold retry that a failed warm start would get is not started (lock-step runs both to the end)."""
    tight = dataclasses.replace(PARAMS, solver=dataclasses.replace(PARAMS.solver, kind=SolverKind.ipopt,
                                                                   cold_kind=SolverKind.ipopt, time_budget=0.001))
    sup = TrajectorySupervisor(track, tight, VEHICLE)

    def cycle(now: float, lockstep: bool):
        return sup.plan(PlanningInput(now=now, reference=straight_reference(100.0 + 10.0 * (now - 3.0), 10.0, stamp=now),
                                      ego=ego_at(100.0 + 10.0 * (now - 3.0), stamp=now), objects=ObjectList(now, ()),
                                      route=straight_route, lockstep=lockstep)).report

    unbounded = cycle(3.0, lockstep=True)
    assert unbounded.success and unbounded.iterations > 3  # the problem needs more than the deadline allows
    warm = cycle(3.1, lockstep=False)  # a warm start from the plan above, then the deadline
    assert not warm.success and warm.solver_status == "User_Requested_Stop", warm.reason
    assert warm.iterations <= 3 and "wall-time budget spent after 1 solve(s): no retry" in warm.reason
    assert 0.0 < sup.longest_iteration


def test_an_object_reported_without_extent_is_kept_clear_of_not_an_internal_error(supervisors, straight_route):
    """Perception may report a box of 0 (or -0.0) m: it is an object of unknown size (the smallest box,
    planning_common.object_motion.object_extent), as in the fallback and the validator."""
    sup = fresh(supervisors(SolverKind.fatrop))
    now = 3.0
    sized = dataclasses.replace(car(7, 130.0, 0.0), length=-0.0, width=0.0)
    result = sup.plan(PlanningInput(now=now, reference=straight_reference(100.0, 10.0, stamp=now),
                                    ego=ego_at(100.0, stamp=now), objects=ObjectList(now, (sized,)),
                                    route=straight_route, lockstep=True))
    assert result.report.solver_status != "internal_error" and "box extents" not in result.report.reason
    if result.report.success:  # a plan past the point must not go through it
        reached = result.trajectory.x[-1]
        assert reached < 130.0 - VEHICLE.dimensions.rear_axle_to_front_bumper


def test_the_solver_refuses_a_non_finite_or_absurd_number_before_solving(supervisors):
    from trajectory_supervision_node.ocp import UnsolvableInput

    ocp = supervisors(SolverKind.fatrop).ocp
    x0 = np.zeros(7)
    parameters = np.zeros(ocp.P.numel())
    guess = np.zeros(ocp.n_w)
    for bad_x0, bad_parameters, bad_guess in ((x0, parameters + np.nan, guess), (x0 + 1e300, parameters, guess),
                                              (x0, parameters, guess + np.inf)):
        with pytest.raises(UnsolvableInput, match="refused before the solve"):
            ocp.solve(bad_x0, bad_parameters, bad_guess)


def test_the_output_is_stamped_with_the_ego_state_it_starts_from_not_the_clock(supervisors, straight_route):
    sup = fresh(supervisors(SolverKind.fatrop))
    now, measured = 3.0, 2.9  # the ego state is 0.1 s old when the cycle runs
    result = sup.plan(PlanningInput(now=now, reference=straight_reference(100.0, 10.0, stamp=measured),
                                    ego=ego_at(101.0, stamp=measured), objects=ObjectList(measured, ()),
                                    route=straight_route, lockstep=True))
    assert result.report.success, result.report.reason
    assert result.trajectory.stamp == measured and result.trajectory.x[0] == pytest.approx(101.0)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_is_rejected_without_a_solve(supervisors, straight_route, kind, case, monkeypatch):
    sup = fresh(supervisors(kind))
    now = 3.0
    good = PlanningInput(now=now, reference=straight_reference(100.0, 10.0, stamp=now), ego=ego_at(100.0, stamp=now),
                         objects=ObjectList(now, ()), route=straight_route, lockstep=True)
    # the good input is accepted (so the rejection below is due to the one change)
    assert sup.plan(good).report.success
    fresh(sup)
    calls = []
    original = sup.ocp.solve
    monkeypatch.setattr(sup.ocp, "solve", lambda *a, **k: calls.append(1) or original(*a, **k))
    change, reason = BAD_INPUTS[case]
    bad = change(good)
    result = sup.plan(bad)
    report = result.report
    assert not report.success
    assert result.trajectory is None and result.ego_circles is None
    assert report.solver_status == "rejected_input"
    assert report.iterations == 0 and report.output_sequence_number == 0
    assert reason in report.reason, report.reason
    assert calls == []
    # after a rejection the next plan starts from the measured state
    result = sup.plan(good)
    assert result.report.success and result.report.initialization is Initialization.VEHICLE_STATE


def test_standstill_reference_gives_standstill(supervisors, straight_route):
    sup = fresh(supervisors())
    t = np.arange(51) * 0.1
    ref = reference(t, np.full(51, 120.0), np.zeros(51), 0.0, 0.0)
    ego = ego_at(120.0, 0.2, 0.02, v=0.0, steering=0.05)
    result = step(sup, ref, ego, straight_route)
    assert result.report.success, result.report.reason
    tr = result.trajectory
    assert len(tr) == N_OUT
    assert np.all(tr.velocity == 0.0) and np.all(tr.acceleration == 0.0)
    assert np.all(tr.x == 120.0) and np.all(tr.y == 0.2) and np.allclose(tr.heading, 0.02)
    assert np.allclose(tr.steering_angle, 0.05)
    assert result.report.iterations == 0


# --------------------------------------------------------------------------- 5. infeasible


def test_wall_right_in_front_fails_cleanly(supervisors, straight_route):
    sup = fresh(supervisors())
    ego = ego_at(100.0, v=15.0)
    # a wall of stopped cars across the lane (and beyond), 3 m in front of the front bumper
    wall_x = 100.0 + FRONT + 3.0 + 0.9
    wall = [car(20 + i, wall_x, y, heading=math.pi / 2) for i, y in enumerate((-4.0, 0.0, 4.0))]
    ref = straight_reference(100.0, 15.0)
    result = step(sup, ref, ego, straight_route, wall)
    report = result.report
    assert not report.success
    assert result.trajectory is None
    assert report.output_sequence_number == 0
    assert report.iterations > 0
    assert "slack" in report.reason or "independent check" in report.reason, report.reason
    assert report.max_slack["obstacles"] > TOL or report.max_violation["obstacles"] > TOL


# --------------------------------------------------------------------------- 6. warm start


def test_warm_start_and_replan_from_vehicle(supervisors, straight_route):
    sup = fresh(supervisors())
    ego, now = ego_at(100.0), 0.0
    first = step(sup, straight_reference(100.0, 10.0, stamp=now), ego, straight_route, now=now)
    assert first.report.success and first.report.initialization is Initialization.VEHICLE_STATE
    now = 0.1
    ego = next_ego(first, now)
    second = step(sup, straight_reference(ego.pose.x, 10.0, stamp=now), ego, straight_route, now=now)
    assert second.report.success, second.report.reason
    assert second.report.initialization is Initialization.PREVIOUS_PLAN
    assert not second.trajectory.initialized_from_vehicle_state
    assert second.trajectory.sequence_number == first.trajectory.sequence_number + 1
    # the plan continues the previous one
    assert second.trajectory.x[0] == pytest.approx(first.trajectory.x[1], abs=1e-6)
    now = 0.2
    ego = next_ego(second, now)
    ref = straight_reference(ego.pose.x, 10.0, stamp=now)
    # 1 m sideways puts the ego's covering circles (radius 1.22 m + 0.1 m margin) outside the 3.5 m lane:
    # replanned from the vehicle, and no trajectory can be inside the corridor 0.1 s later
    jumped = dataclasses.replace(ego, pose=Pose2D(ego.pose.x, ego.pose.y + 1.0, ego.pose.heading))
    out = step(sup, ref, jumped, straight_route, now=now)
    assert out.report.initialization is Initialization.VEHICLE_STATE
    assert not out.report.success and out.trajectory is None and "corridor" in out.report.reason
    # after that failure the next cycle starts from the vehicle anyway: rebuild a consistent plan first
    ego = dataclasses.replace(ego, stamp=now)
    again = step(sup, ref, ego, straight_route, now=now)
    assert again.report.success and again.report.initialization is Initialization.VEHICLE_STATE
    now = 0.3
    ego = next_ego(again, now)
    ref = straight_reference(ego.pose.x, 10.0, stamp=now)
    on_plan = step(sup, ref, ego, straight_route, now=now)
    assert on_plan.report.success and on_plan.report.initialization is Initialization.PREVIOUS_PLAN
    # 0.4 m sideways (beyond the 0.25 m replan threshold, still drivable in the lane)
    now = 0.4
    ego = next_ego(on_plan, now)
    ref = straight_reference(ego.pose.x, 10.0, stamp=now)
    jumped = dataclasses.replace(ego, pose=Pose2D(ego.pose.x, ego.pose.y + 0.4, ego.pose.heading))
    third = step(sup, ref, jumped, straight_route, now=now)
    assert third.report.success, third.report.reason
    assert third.report.initialization is Initialization.VEHICLE_STATE
    assert third.trajectory.initialized_from_vehicle_state
    assert third.trajectory.y[0] == pytest.approx(jumped.pose.y, abs=1e-9)


# --------------------------------------------------------------------------- 7. yield or go


CROSS_X = 140.0  # m, where the crossing car's path meets the lane
CROSS_Y0, CROSS_V = -20.0, 4.0  # it drives north from here, reaching y = 0 at 5 s
EGO_V = 12.0


def crossing_car() -> TrackedObject:
    return car(30, CROSS_X, CROSS_Y0, heading=math.pi / 2, velocity=(0.0, CROSS_V))


def go_reference() -> Trajectory:
    return straight_reference(100.0, EGO_V)  # rear axle past the crossing at 3.3 s


def yield_reference() -> Trajectory:
    # brake to stand still with the rear axle 10 m before the crossing
    stop = CROSS_X - 10.0 - 100.0
    return straight_reference(100.0, EGO_V, a=-EGO_V ** 2 / (2 * stop))


def ego_first(t, x) -> bool:
    """Does the ego's rear axle reach the crossing before the crossing car's centre reaches the lane?"""
    object_time = -CROSS_Y0 / CROSS_V
    reached = np.nonzero(np.asarray(x) >= CROSS_X)[0]
    return bool(reached.size) and float(t[reached[0]]) < object_time


def first_cycle_guess(sup, ref, ego, route, objects):
    """A fresh supervisor's first cycle up to its guess: (inputs, route corridor cache, x0, states, controls)
    -- what a first (cold) call starts from, through the core's own helpers."""
    fresh(sup)
    inputs = PlanningInput(now=0.0, reference=ref, ego=ego, objects=ObjectList(0.0, tuple(objects)), route=route,
                           lockstep=True)
    cache, problem = sup._corridor_for(route)
    assert problem is None and sup._locate(cache.corridor, ego) is None
    x0, _ = sup._initial_state(inputs)
    states, controls = sup._guess_from_reference(ref, x0, 0.0)
    return inputs, cache, x0, states, controls


def perturbed_solve(sup, ref, ego, route, objects, rng, spread=0.1):
    """One solve of the core's OCP from a perturbed initial guess, through the core's own helpers."""
    inputs, cache, x0, states, controls = first_cycle_guess(sup, ref, ego, route, objects)
    # speed profile scaled by 1 +- spread plus 0.3 m/s noise, positions re-integrated along the (straight)
    # guess, jerk noise
    factor = rng.uniform(1.0 - spread, 1.0 + spread)
    states = states.copy()
    states[1:, IV] = np.clip(states[1:, IV] * factor + rng.normal(0.0, 0.3, len(states) - 1), 0.0, LIMITS.velocity[1])
    states[1:, IX] = x0[IX] + np.cumsum(states[:-1, IV] * sup.params.dt)
    states[:, 2] = states[:, IX] - x0[IX]
    controls = controls.copy()
    controls[:, 0] = np.clip(rng.normal(0.0, 0.5, len(controls)), *LIMITS.jerk)
    parameters = sup._parameters(ref, cache.corridor, inputs.objects, states, 0.0)
    w = sup.ocp.pack(states, controls, terminal=sup._extend(states[-1]))
    cold = {"cold": True} if "cold" in inspect.signature(sup.ocp.solve).parameters else {}
    solution = sup.ocp.solve(x0, parameters, w, **cold)
    trajectory = sup._trajectory(solution, 0.0, Initialization.VEHICLE_STATE)
    report = check_trajectory(trajectory, vehicle=VEHICLE, params=sup.params, corridor=cache.corridor,
                              objects=inputs.objects, first_point=1)
    return solution, trajectory, report


_FLIPS = ("the bare OCP (no intent check) has two optima: from speed guesses scaled by 0.6..1.4 it lands in "
          "the other one (measured 4/20 go -> yield, 2/20 yield -> go); the core's intent check re-solves or "
          "fails, see test_core_output_keeps_the_reference_intent_from_20_perturbed_warm_starts")


@pytest.mark.long
@pytest.mark.parametrize("spread", [0.1, pytest.param(0.4, marks=pytest.mark.xfail(strict=True, reason=_FLIPS))])
@pytest.mark.parametrize("intent", ["go", "yield"])
def test_yield_or_go_follows_the_reference_intent(supervisors, straight_route, intent, spread):
    sup = supervisors()
    ref = go_reference() if intent == "go" else yield_reference()
    wants_first = ego_first(ref.t, ref.x)
    assert wants_first is (intent == "go")
    objects = [crossing_car()]
    ego = ego_at(100.0, v=EGO_V)
    # the plain step agrees
    result = step(fresh(sup), ref, ego, straight_route, objects)
    assert_drivable(sup, result, objects)
    assert ego_first(result.trajectory.t, result.trajectory.x) is wants_first
    rng = np.random.default_rng(20240611 + (intent == "yield"))
    for trial in range(20):
        solution, trajectory, report = perturbed_solve(sup, ref, ego, straight_route, objects, rng, spread)
        assert solution.converged, (trial, solution.solver_status)
        assert report.max_violation["obstacles"] <= TOL, (trial, report.max_violation)
        assert float(np.max(solution.obstacle_slack[1:])) <= TOL, trial
        assert ego_first(trajectory.t, trajectory.x) is wants_first, (trial, trajectory.x[-1])


def perturbed_previous_plan(sup, ref, ego, route, objects, rng, spread):
    """Make the supervisor's warm start a perturbed plan: the reference's guess with its jerk profile
    replaced by noise that scales the speed by 1 +- ``spread`` over the horizon (what a previous
    cycle in another optimum would leave behind)."""
    from trajectory_supervision_node.core import _Previous
    from trajectory_supervision_node.ocp import Solution

    _, _, x0, states, controls = first_cycle_guess(sup, ref, ego, route, objects)
    controls = controls.copy()
    target = rng.uniform(1.0 - spread, 1.0 + spread) * EGO_V
    controls[:, 0] = np.clip((target - EGO_V) / 2.0 + rng.normal(0.0, 0.5, len(controls)), *LIMITS.jerk)
    states = sup._rollout(x0, controls)
    zeros = np.zeros(len(states))
    solution = Solution(states=states, controls=controls, corridor_slack=zeros, obstacle_slack=zeros,
                        w=sup.ocp.pack(states, controls), lam_w=np.zeros(sup.ocp.n_w), lam_g=np.zeros(sup.ocp.n_g),
                        solver_status="injected", iterations=0, converged=True, solve_time=0.0)
    sup._previous = _Previous(solution, 0.0)


@pytest.mark.long
@pytest.mark.parametrize("kind", [SolverKind.fatrop, SolverKind.ipopt])
@pytest.mark.parametrize("intent", ["go", "yield"])
def test_core_output_keeps_the_reference_intent_from_20_perturbed_warm_starts(supervisors, straight_route, intent,
                                                                               kind):
    """Whatever optimum a perturbed warm start leads the solver into, the published output passes the
    crossing car in the reference's order: the core re-solves from the reference or fails, and here it
    must succeed every time."""
    sup = supervisors(kind)
    ref = go_reference() if intent == "go" else yield_reference()
    wants_first = ego_first(ref.t, ref.x)
    objects = [crossing_car()]
    ego = ego_at(100.0, v=EGO_V)
    rng = np.random.default_rng(7 + (intent == "yield"))
    for trial in range(20):
        perturbed_previous_plan(sup, ref, ego, straight_route, objects, rng, spread=0.5)
        result = step(sup, ref, ego, straight_route, objects, now=0.0)
        assert_drivable(sup, result, objects)
        assert ego_first(result.trajectory.t, result.trajectory.x) is wants_first, (trial, result.trajectory.x[-1])


# --------------------------------------------------------------------------- 8. where the reference comes to rest


@pytest.mark.parametrize("behind, initialization", [(0.4, Initialization.PREVIOUS_PLAN),
                                                    (0.6, Initialization.VEHICLE_STATE)])
def test_a_vehicle_behind_its_plan_beyond_the_longitudinal_threshold_is_replanned(supervisors, straight_route,
                                                                                  behind, initialization):
    sup = fresh(supervisors())
    first = step(sup, straight_reference(100.0, 10.0), ego_at(100.0), straight_route, now=0.0)
    ego = next_ego(first, 0.1)
    lagging = dataclasses.replace(ego, pose=Pose2D(ego.pose.x - behind, ego.pose.y, ego.pose.heading))
    out = step(sup, straight_reference(lagging.pose.x, 10.0, stamp=0.1), lagging, straight_route, now=0.1)
    assert out.report.success, out.report.reason
    # 0.5 m is the threshold: a plan that runs ahead of the vehicle would take it past where the reference stops
    assert out.report.initialization is initialization


def _rest_x(trajectory: Trajectory) -> float:
    return float(trajectory.x[trajectory.final_rest_index(PARAMS.standstill_reference_speed)])


def test_the_output_never_rests_beyond_the_reference_standstill_point(supervisors, straight_route):
    """A plan from the previous cycle that runs ahead of a braking reference (the vehicle lagged it) must still
    come to rest where the reference does, not where its own momentum would carry it."""
    sup = fresh(supervisors())
    ref = straight_reference(100.0, 4.0, a=-1.0, horizon=5.0)  # rests at x = 108 m after 4 s
    rest = _rest_x(ref)
    out = step(sup, ref, ego_at(100.0, v=4.0, a=-1.0), straight_route, now=0.0)
    assert out.report.success, out.report.reason
    assert _rest_x(out.trajectory) <= rest + TOL
    assert np.all(out.trajectory.velocity >= 0.0)  # the validator's speed bound is exact, even at rest
    # The vehicle lagged by 0.4 m (within the replan threshold: the OCP starts 0.4 m ahead of it, on the
    # previous plan) and the reference is replanned from the vehicle to the same point.
    ego = next_ego(out, 0.1)
    lagging = dataclasses.replace(ego, pose=Pose2D(ego.pose.x - 0.4, ego.pose.y, ego.pose.heading))
    v = lagging.velocity
    again = straight_reference(lagging.pose.x, v, a=-v * v / (2.0 * (rest - lagging.pose.x)), stamp=0.1)
    second = step(sup, again, lagging, straight_route, now=0.1)
    assert second.report.initialization is Initialization.PREVIOUS_PLAN
    assert second.report.success, second.report.reason
    assert _rest_x(second.trajectory) <= _rest_x(again) + 0.02


# --------------------------------------------------------------------------- bounds shared with the validator


def test_values_past_a_bound_by_round_off_are_put_on_it_and_farther_ones_stay():
    low, high = VEHICLE.limits.ocp.jerk
    tolerance = PARAMS.solver.check_tolerance
    # -4.000000006 m/s^3: the jerk of a recorded stop for a yellow light, refused by the validator's exact bound
    values = np.array([low - 6e-9, low - 10 * tolerance, high + 1e-9, high + 10 * tolerance, 0.5 * high])
    assert onto_bounds(values, (low, high), tolerance).tolist() == [low, low - 10 * tolerance, high,
                                                                    high + 10 * tolerance, 0.5 * high]


def test_a_hard_stop_is_published_within_the_bounds_exactly(supervisors, straight_route):
    sup = fresh(supervisors())
    # a car standing 26 m ahead of the ego at 10 m/s: the braking builds up at the jerk bound
    result = step(sup, straight_reference(100.0, 10.0), ego_at(100.0, v=10.0), straight_route, [car(7, 126.0, 0.0)])
    assert result.report.success, result.report.reason
    tr, limits = result.trajectory, VEHICLE.limits.ocp
    for column, (low, high) in (("velocity", limits.velocity), ("acceleration", limits.acceleration),
                                ("jerk", limits.jerk), ("steering_angle", limits.steering_angle),
                                ("steering_rate", limits.steering_rate)):
        values = getattr(tr, column)
        assert values.min() >= low and values.max() <= high, (column, values.min(), values.max())
    assert tr.jerk.min() == pytest.approx(limits.jerk[0], abs=1e-3)  # the bound it shares with the validator is active
