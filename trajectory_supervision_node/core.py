"""The trajectory supervision's pure core: reference in, drivable trajectory or failure out (no ROS).

Each cycle (:meth:`TrajectorySupervisor.step`):

1. validate the inputs -- a reference with NaN, fewer than two points, time going
   backwards or too old, a missing/stale/NaN ego state, missing/stale/NaN objects, a
   missing or undrivable route: a failed report with the reason, and the solver is not called;
2. a standstill reference with the vehicle standing still gives a standstill trajectory;
3. choose the initial state (bi-level stabilisation): the state on the previously
   published trajectory at ``now``, unless the vehicle deviates from it beyond a
   threshold (speed, longitudinal, lateral, heading, steering), stands still, or the last cycle
   failed -- then the measured state;
4. build the initial guess (the previous solution shifted by the elapsed time and rolled
   out from the initial state, else the reference itself), match the reference, the
   corridor and the nearest object circles to it, and solve the OCP (:mod:`.ocp`);
5. re-evaluate every constraint group on the output with the independent
   :mod:`.checker`; success needs a converged solve, slack within its tolerance, every
   group within the check tolerance and -- outside lock-step simulation -- the real-time
   budget met. On failure there is no trajectory, only the report.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from planning_common.freshness import stamp_problem
from planning_common.maps import Corridor, HDMap
from planning_common.maps.route_tracker import RouteTracker
from planning_common.planning import Health, PlanningInput
from planning_common.supervision import Initialization, SupervisionReport, reference_source
from planning_common.object_motion import object_extent, object_pose_hypotheses
from planning_common.plausibility import implausible_ego, implausible_objects, implausible_trajectory
from planning_common.geometry import covering_circles_local, wrap_angle
from planning_common.scene import EgoState, ObjectList, Route
from planning_common.resampling import states_at
from planning_common.trajectory import POINT_FIELDS, Trajectory, TrajectorySource
from planning_common.vehicle import VehicleParams
from trajectory_supervision_node.checker import CONSTRAINT_GROUPS, check_trajectory
from trajectory_supervision_node.intent import changed_order, passage_order
from trajectory_supervision_node.matching import circle_centres, match_reference
from trajectory_supervision_node.ocp import IA, IDELTA, IPSI, IS, IV, IX, IY, NX, PARK_DISTANCE, Solution, \
    SupervisionOCP, UnsolvableInput
from trajectory_supervision_node.params import SupervisionParams

#: Radius (m) of a parked object-circle slot.
_PARKED_RADIUS = 0.1
#: Lane-change blend of the route corridor per m/s of the route's top speed (as the fallback plans it).
@dataclass(frozen=True)
class SupervisionResult:
    trajectory: Trajectory | None  # source SUPERVISED, only on success
    report: SupervisionReport
    ego_circles: np.ndarray | None  # (N+1, n, 2) circle centres of the output
    ego_radius: float  # m
    corridor_left: np.ndarray | None  # (M, 2) corridor edges over the output's extent
    corridor_right: np.ndarray | None

    # ``planning_common.planning.PlannerOutput``: what the node's diagnostics say.

    @property
    def reason(self) -> str:
        return "supervised" if self.report.success else f"failed: {self.report.reason}"

    @property
    def health(self) -> Health:
        return Health.OK if self.report.success else Health.WARN

    def diagnostic_values(self) -> dict[str, str]:
        report = self.report
        return {"success": str(report.success).lower(), "reason": report.reason,
                "solver_status": report.solver_status, "iterations": str(report.iterations),
                "solve_time_ms": f"{report.solve_time * 1e3:.2f}",
                "realtime_budget_exceeded": str(report.realtime_budget_exceeded).lower(),
                "initialization": report.initialization.name,
                "reference_sequence_number": str(report.reference_sequence_number),
                "output_sequence_number": str(report.output_sequence_number)}


@dataclass
class _Previous:
    """The last published output, which the next cycle starts from (none after a failure)."""

    solution: Solution
    stamp: float  # s, time of the solution's first point


def _past(deadline: float | None) -> bool:
    return deadline is not None and time.perf_counter() >= deadline


def onto_bounds(values: np.ndarray, bounds: tuple[float, float], tolerance: float) -> np.ndarray:
    """``values`` with those outside ``bounds`` by at most ``tolerance`` put on the bound: the solver's
    tolerance at an active bound, not a plan beyond it. Farther ones stay, for the checks to fail."""
    clipped = np.clip(values, *bounds)
    return np.where(np.abs(values - clipped) <= tolerance, clipped, values)


def _zero_groups() -> dict[str, float]:
    return {group: 0.0 for group in CONSTRAINT_GROUPS}


class TrajectorySupervisor:
    """One OCP, built at construction, solved once per :meth:`step`."""

    def __init__(self, hdmap: HDMap, params: SupervisionParams, vehicle: VehicleParams) -> None:
        self.hdmap = hdmap
        self.params = params
        self.vehicle = vehicle
        self.ocp = SupervisionOCP(params, vehicle)
        self.times = np.arange(params.steps + 1) * params.dt
        self.ego_offsets = self.ocp.ego.offsets
        self.ego_radius = self.ocp.ego.radius
        self._previous: _Previous | None = None
        self.route_tracker = RouteTracker(hdmap, vehicle, params.lane_change_time)
        self._sequence = 0
        self.longest_iteration = 0.0  # s, the longest single solver iteration of any solve so far
        # The object list (held, so compared by identity) and time the cached hypotheses are for.
        self._hypotheses_key: tuple[ObjectList, float] | None = None
        self._hypotheses_value: list = []

    def forget(self) -> None:
        """Drop the warm start and the last corridor position: the next step starts as the first one
        (from the measured state, guessed from the reference, the corridor searched whole)."""
        self._previous = None
        self.route_tracker.forget()

    # ------------------------------------------------------------------ the cycle

    def plan(self, inputs: PlanningInput) -> SupervisionResult:
        """One cycle (``planning_common.planning.Planner``): the supervised reference, or why not.

        Outside lock-step the cycle's solves share one wall-clock deadline, ``solver.time_budget`` from
        the call less ``solver.cycle_reserve`` (kept for the check and the output): an Ipopt solve stops
        at its first iteration past it and no further solve starts after it, so a cycle overruns its
        budget by at most one iteration. fatrop, which has no per-iteration hook, runs first and is
        bounded by ``solver.fatrop_max_iterations``.
        """
        sp = self.params.solver
        deadline = None if inputs.lockstep else time.perf_counter() + sp.time_budget - sp.cycle_reserve
        reference_sequence = inputs.reference.sequence_number if inputs.reference is not None else 0
        problem = self._input_problem(inputs)
        cache = None
        if problem is None:
            cache, problem = self._corridor_for(inputs.route)
        if problem is None:
            problem = self._locate(cache.corridor, inputs.ego)
        if problem is not None:
            # Say also which inputs arrived unusable (the planner sees them as missing).
            return self._failure(inputs, reference_sequence, "; ".join([problem, *inputs.problems]), "rejected_input")
        # Plan from the time of the measured state, not the node clock: the OCP's first point is the ego
        # state, so the output is stamped with its stamp (the stack's convention, as the fallback does) and
        # the reference, the objects' predictions and the warm start are all taken at those same times.
        inputs = dataclasses.replace(inputs, now=inputs.ego.stamp)
        try:
            return self._supervise(inputs, cache.corridor, reference_sequence, deadline)
        except UnsolvableInput as error:
            return self._failure(inputs, reference_sequence, str(error), "rejected_input")

    def _supervise(self, inputs: PlanningInput, corridor: Corridor, reference_sequence: int,
                   deadline: float | None) -> SupervisionResult:
        """The solves of one cycle on checked inputs, and their verdict."""
        ego, reference = inputs.ego, inputs.reference
        if (float(np.max(reference.velocity)) <= self.params.standstill_reference_speed
                and abs(ego.velocity) <= self.params.replan.standstill_speed):
            return self._standstill(inputs, corridor)

        x0, initialization = self._initial_state(inputs)
        objects, now = inputs.objects, inputs.now
        # Where the reference comes to rest, the output must rest too, never beyond it.
        rest = reference.rest_path(self.params.standstill_reference_speed, (x0[IX], x0[IY]))
        s_max = math.inf if rest is None else rest[1]
        reference_states, reference_controls = self._guess_from_reference(reference, x0, now)
        attempts = self._warm_guess(inputs, x0)
        attempts.append((self._stop_before_blocked(reference_states, objects, now), reference_controls,
                         (None, None), True))
        iterations, solve_time, spent = 0, 0.0, None
        for attempt, (guess_states, guess_controls, lam, cold) in enumerate(attempts):
            # A warm start that fails or changes the order of passage (the scene changed under it)
            # gets one cold retry from the reference.
            if attempt > 0 and _past(deadline):
                spent = f"wall-time budget spent after {attempt} solve(s): no retry"
                break
            parameters = self._parameters(reference, corridor, objects, guess_states, now)
            w_guess = self.ocp.pack(guess_states, guess_controls, terminal=self._extend(guess_states[-1]))
            solution = self.ocp.solve(x0, parameters, w_guess, *lam, cold=cold, s_max=s_max, deadline=deadline)
            self._note(solution)
            iterations += solution.iterations
            solve_time += solution.solve_time
            trajectory = self._trajectory(solution, now, initialization)
            report = check_trajectory(trajectory, vehicle=self.vehicle, params=self.params, corridor=corridor,
                                      objects=objects, first_point=1, corridor_s_hint=self.route_tracker.last_s)
            if solution.converged and report.violated(self.params.solver.check_tolerance) and not _past(deadline):
                # The corridor and the object pairs were matched on the guess; re-match them on the
                # solution and solve once more from it (the iterate may have moved along a tangent).
                parameters = self._parameters(reference, corridor, objects, solution.states, now)
                solution = self.ocp.solve(x0, parameters, solution.w, solution.lam_w, solution.lam_g, cold=cold,
                                          s_max=s_max, deadline=deadline)
                self._note(solution)
                iterations += solution.iterations
                solve_time += solution.solve_time
                trajectory = self._trajectory(solution, now, initialization)
                report = check_trajectory(trajectory, vehicle=self.vehicle, params=self.params, corridor=corridor,
                                          objects=objects, first_point=1, corridor_s_hint=self.route_tracker.last_s)
            intent = self._changed_intent(reference_states, solution.states, objects, now) if solution.converged else None
            if solution.converged and intent is None:
                break
        return self._verdict(inputs, reference_sequence, solution, trajectory, report, initialization,
                             iterations, solve_time, corridor, "; ".join(r for r in (intent, spent) if r) or None)

    def _note(self, solution: Solution) -> None:
        self.longest_iteration = max(self.longest_iteration, solution.longest_iteration)

    def _verdict(self, inputs, reference_sequence, solution, trajectory, report, initialization, iterations,
                 solve_time, corridor, intent: str | None = None) -> SupervisionResult:
        sp = self.params.solver
        budget_exceeded = solve_time > sp.time_budget
        slack = _zero_groups()
        # Corridor slack within the OCP's allowance leaves the margin itself intact (the check verifies it).
        slack["corridor"] = max(0.0, float(np.max(solution.corridor_slack[1:], initial=0.0))
                                - self.params.corridor.ocp_allowance)
        slack["obstacles"] = float(np.max(solution.obstacle_slack[1:], initial=0.0))
        reasons = []
        if not solution.converged:
            reasons.append(f"solver did not converge ({solution.solver_status})")
        if max(slack.values()) > sp.slack_tolerance:
            reasons.append("soft constraints needed slack " + ", ".join(
                f"{g} {v:.3g}" for g, v in slack.items() if v > sp.slack_tolerance))
        violated = report.violated(sp.check_tolerance)
        if violated:
            reasons.append("independent check: " + ", ".join(
                f"{g} {report.max_violation[g]:.3g}" for g in violated))
        if intent is not None:
            reasons.append(intent)
        overrun = self._rest_overrun(inputs.reference, trajectory)
        if overrun > sp.check_tolerance:
            reasons.append(f"ends {overrun:.3g} m past the reference's standstill point")
        if budget_exceeded and not inputs.lockstep:
            reasons.append(f"solve took {solve_time * 1e3:.1f} ms, budget {sp.time_budget * 1e3:.1f} ms")
        success = not reasons
        if success:
            self._sequence += 1
            trajectory = dataclasses.replace(trajectory, sequence_number=self._sequence)
        # After a failure the next plan starts from the measured state.
        self._previous = _Previous(solution, inputs.now) if success else None
        status = SupervisionReport(
            stamp=inputs.now, reference_sequence_number=reference_sequence,
            reference_source=reference_source(inputs.reference),
            output_sequence_number=self._sequence if success else 0, success=success,
            solver_status=solution.solver_status, iterations=iterations, solve_time=solve_time,
            realtime_budget_exceeded=budget_exceeded, initialization=initialization,
            max_violation=dict(report.max_violation), max_slack=slack, reason="; ".join(reasons))
        circles = circle_centres(solution.states, self.ego_offsets)
        left, right = self._corridor_edges(corridor, solution.states) if success else (None, None)
        return SupervisionResult(trajectory if success else None, status, circles if success else None,
                                 self.ego_radius, left, right)

    def _rest_overrun(self, reference: Trajectory, output: Trajectory) -> float:
        """How far (m) the output's last point lies past the point where the reference comes to rest,
        measured on the reference's path (independent of the OCP's own distance state); 0 when the
        reference does not come to rest or the output stays behind it."""
        rest = reference.rest_path(self.params.standstill_reference_speed, (output.x[-1], output.y[-1]))
        return 0.0 if rest is None else max(-rest[1], 0.0)

    # ------------------------------------------------------------------ inputs

    def _input_problem(self, inputs: PlanningInput) -> str | None:
        """Why the inputs cannot be supervised; None when they can."""
        p, now = self.params, inputs.now
        ref = inputs.reference
        if ref is None:
            return "no reference received"
        if len(ref) < 2:
            return f"reference has {len(ref)} point(s), needs at least 2"
        if not ref.is_finite():
            return "reference holds NaN or infinity"
        if np.any(np.diff(ref.t) <= 0.0):
            return "reference time goes backwards (time_from_start not strictly increasing)"
        problem = implausible_trajectory(ref, "reference")  # finite but absurd values make the solver loop
        if problem:
            return problem
        problem = stamp_problem("reference", now, ref.stamp, p.reference_timeout, p.future_tolerance)
        if problem:
            return problem
        ego = inputs.ego
        if ego is None:
            return "no ego state received"
        if not ego.is_finite():
            return "ego state holds NaN or infinity"
        problem = implausible_ego(ego)
        if problem:
            return problem
        problem = stamp_problem("ego state", now, ego.stamp, p.ego_timeout, p.future_tolerance)
        if problem:
            return problem
        objects = inputs.objects
        if objects is None:
            return "no objects received"
        problem = stamp_problem("objects", now, objects.stamp, p.objects_timeout, p.future_tolerance)
        if problem:
            return problem
        if not all(obj.is_finite() for obj in objects.objects):
            return "objects hold NaN or infinity"
        problem = implausible_objects(objects)
        if problem:
            return problem
        if inputs.route is None:
            return "no route received"
        if not inputs.route.is_valid():
            return "route invalid (empty or NaN goal)"
        return None

    def _corridor_for(self, route: Route) -> tuple[RouteTracker | None, str | None]:
        """The route's corridor (``planning_common.maps.RouteTracker``, built once per route)."""
        _, problem = self.route_tracker.update(route)
        return (None, problem) if problem else (self.route_tracker, None)

    def _locate(self, corridor: Corridor, ego: EgoState) -> str | None:
        at = self.route_tracker.locate(ego)
        if not (at.right_bound - 1.0 <= at.lateral <= at.left_bound + 1.0) or not -5.0 <= at.s <= corridor.length:
            self.route_tracker.accept(None)
            return f"ego is not on the route corridor ({at.lateral:.1f} m beside, s = {at.s:.1f} m)"
        self.route_tracker.accept(at)
        return None

    # ------------------------------------------------------------------ initial state and guess

    def _measured_state(self, ego: EgoState) -> np.ndarray:
        limits = self.vehicle.limits.ocp
        # Clipped into the bounds: a measured state outside them (noise, a hard brake) would make
        # the first interval infeasible, and the plan has to bring the vehicle back inside anyway.
        return np.array([ego.pose.x, ego.pose.y, 0.0,
                         float(np.clip(ego.velocity, *limits.velocity)),
                         float(np.clip(ego.acceleration, *limits.acceleration)), ego.pose.heading,
                         float(np.clip(ego.steering_angle, -self.ocp.delta_max, self.ocp.delta_max))])

    def _initial_state(self, inputs: PlanningInput) -> tuple[np.ndarray, Initialization]:
        ego, previous, replan = inputs.ego, self._previous, self.params.replan
        measured = self._measured_state(ego)
        if previous is None:
            return measured, Initialization.VEHICLE_STATE
        elapsed = inputs.now - previous.stamp
        if not 0.0 <= elapsed <= float(self.times[-1]):
            return measured, Initialization.VEHICLE_STATE
        on_plan = self._interpolate_states(previous.solution.states, elapsed)
        heading = on_plan[IPSI]
        dx, dy = ego.pose.x - on_plan[IX], ego.pose.y - on_plan[IY]
        lateral = -dx * math.sin(heading) + dy * math.cos(heading)
        longitudinal = dx * math.cos(heading) + dy * math.sin(heading)
        deviations = (abs(ego.velocity - on_plan[IV]) > replan.velocity, abs(lateral) > replan.lateral,
                      abs(longitudinal) > replan.longitudinal,
                      abs(wrap_angle(ego.pose.heading - heading)) > replan.heading,
                      abs(ego.steering_angle - on_plan[IDELTA]) > replan.steering,
                      abs(ego.velocity) < replan.standstill_speed and on_plan[IV] < replan.standstill_speed)
        if any(deviations):
            return measured, Initialization.VEHICLE_STATE
        on_plan[IS] = 0.0
        # Keep the heading continuous with the measured one (the OCP's heading is not wrapped).
        on_plan[IPSI] = ego.pose.heading + wrap_angle(heading - ego.pose.heading)
        return on_plan, Initialization.PREVIOUS_PLAN

    def _interpolate_states(self, states: np.ndarray, t: float) -> np.ndarray:
        return np.array([np.interp(t, self.times, states[:, i]) for i in range(NX)])

    def _warm_guess(self, inputs: PlanningInput, x0: np.ndarray) -> list:
        """The previous solution shifted by the elapsed time and rolled out from ``x0``, as a one-element
        list of (states, controls, duals, cold=False); empty after a failure or without one."""
        previous = self._previous
        if previous is None:
            return []
        elapsed = inputs.now - previous.stamp
        controls = np.column_stack([np.interp(self.times + elapsed, self.times, previous.solution.controls[:, i],
                                              right=0.0) for i in range(2)])
        states = self._rollout(x0, controls)
        # Duals only carry over when no stage shifted (Ipopt; fatrop takes a primal guess only).
        shift = int(round(elapsed / self.params.dt))
        lam = (None, None) if shift != 0 else (previous.solution.lam_w, previous.solution.lam_g)
        return [(states, controls, lam, False)]

    def _guess_from_reference(self, reference: Trajectory, x0: np.ndarray, now: float):
        """The reference at the stage times (held at its ends) as states and controls, starting at ``x0``."""
        rows = states_at(reference, now + self.times - reference.stamp)
        column = {name: rows[:, i] for i, name in enumerate(POINT_FIELDS)}
        heading = np.unwrap(column["heading"])
        heading += x0[IPSI] - heading[0] + wrap_angle(heading[0] - x0[IPSI])  # continuous from x0's heading
        x, y = column["x"], column["y"]
        states = np.column_stack([x, y, np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y))))),
                                  column["velocity"], column["acceleration"], heading,
                                  np.arctan(column["curvature"] * self.vehicle.dimensions.wheelbase)])
        states[0] = x0
        return states, np.column_stack((column["jerk"], column["steering_rate"]))

    def _rollout(self, x0: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """The model integrated from ``x0`` with ``controls`` (same RK4 as the OCP, bounds respected)."""
        limits = self.vehicle.limits.ocp
        states = np.empty((len(controls), NX))
        states[0] = x0
        dt, wheelbase = self.params.dt, self.vehicle.dimensions.wheelbase

        def rhs(x, u):
            return np.array([x[IV] * math.cos(x[IPSI]), x[IV] * math.sin(x[IPSI]), x[IV], x[IA], u[0],
                             x[IV] * math.tan(x[IDELTA]) / wheelbase, u[1]])

        for k in range(len(controls) - 1):
            x, u = states[k], controls[k]
            k1 = rhs(x, u)
            k2 = rhs(x + dt / 2 * k1, u)
            k3 = rhs(x + dt / 2 * k2, u)
            k4 = rhs(x + dt * k3, u)
            nxt = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            nxt[IV] = min(max(nxt[IV], limits.velocity[0]), limits.velocity[1])
            nxt[IA] = min(max(nxt[IA], limits.acceleration[0]), limits.acceleration[1])
            nxt[IDELTA] = min(max(nxt[IDELTA], -self.ocp.delta_max), self.ocp.delta_max)
            states[k + 1] = nxt
        return states

    def _extend(self, last: np.ndarray) -> np.ndarray:
        """A guess for x_{N+1}: one more interval at constant speed."""
        nxt = last.copy()
        dt = self.params.dt
        nxt[IX] += last[IV] * dt * math.cos(last[IPSI])
        nxt[IY] += last[IV] * dt * math.sin(last[IPSI])
        nxt[IS] += last[IV] * dt
        return nxt

    # ------------------------------------------------------------------ parameters

    def _parameters(self, reference: Trajectory, corridor: Corridor, objects: ObjectList, states: np.ndarray,
                    now: float) -> np.ndarray:
        layout, n_points = self.ocp.layout, len(states)
        block = np.zeros((n_points, layout.stage_size))
        matched = match_reference(reference, states[:, :2])
        heading = states[:, IPSI] - wrap_angle(states[:, IPSI] - matched.heading)  # within pi of the guess
        block[:, :6] = np.column_stack((matched.x, matched.y, heading, matched.velocity, matched.acceleration,
                                        matched.lateral_acceleration))

        centres = circle_centres(states, self.ego_offsets)  # (K, n, 2)
        s = self.route_tracker.last_s
        window = (s - 10.0, s + 20.0 + float(np.max(states[:, IS]) + 2 * max(self.ego_offsets)))
        frenet = corridor.frenet(centres.reshape(-1, 2), s_range=window)
        profile = corridor.at(frenet.s)
        guess_heading = np.repeat(states[:, IPSI], len(self.ego_offsets))
        # Beyond the corridor's ends its line continues straight (at() holds the end point).
        curvature = np.where((frenet.s < 0.0) | (frenet.s > corridor.length), 0.0, profile.curvature)
        columns = np.column_stack((profile.x, profile.y, guess_heading - wrap_angle(guess_heading - profile.heading),
                                   curvature, profile.left_bound, profile.right_bound))  # (K * n, 6)
        start = layout.corridor_start
        block[:, start:start + layout.CORRIDOR * len(self.ego_offsets)] = columns.reshape(n_points, -1)
        if layout.pairs_per_circle:
            self._fill_obstacles(block, objects, states, now)
        return block.ravel()

    def _hypotheses(self, objects: ObjectList, now: float) -> list:
        """Every object's pose hypotheses ``(H, K, 3)`` at the stage times, once per object list and time."""
        if self._hypotheses_key is None or self._hypotheses_key[0] is not objects or self._hypotheses_key[1] != now:
            obs = self.params.obstacles
            found = []
            for obj in objects.objects:
                hypotheses = object_pose_hypotheses(obj, objects.stamp, now + self.times,
                                                    min_probability=obs.min_probability)
                if hypotheses:
                    found.append((obj, np.stack(hypotheses)))
            self._hypotheses_key, self._hypotheses_value = (objects, now), found
        return self._hypotheses_value

    def _objects_ahead(self, objects: ObjectList, states: np.ndarray, now: float) -> list:
        """``(object, poses (H, K, 3))`` of the nearest objects ahead (at most ``max_objects``) that come
        within the search radius of the planned positions ``states``, nearest first."""
        obs = self.params.obstacles
        ego_x, ego_y, ego_psi = states[0, IX], states[0, IY], states[0, IPSI]
        candidates = []
        for obj, poses in self._hypotheses(objects, now):
            ahead = (obj.pose.x - ego_x) * math.cos(ego_psi) + (obj.pose.y - ego_y) * math.sin(ego_psi)
            if ahead < -obs.behind_distance:
                continue
            gap = float(np.min(np.hypot(poses[:, :, 0] - states[None, :, IX], poses[:, :, 1] - states[None, :, IY])))
            if gap <= obs.search_radius:
                candidates.append((gap, obj.id, obj, poses))
        candidates.sort(key=lambda c: (c[0], c[1]))
        return [(obj, poses) for _, _, obj, poses in candidates[:obs.max_objects]]

    def _object_circles(self, objects: ObjectList, states: np.ndarray, now: float) -> tuple[np.ndarray, np.ndarray]:
        """Circle centres ``(K, C, 2)`` and radii ``(C,)`` of the nearest objects ahead over the stages."""
        centres, radii = [], []
        for obj, poses in self._objects_ahead(objects, states, now):
            local, radius = covering_circles_local(*object_extent(obj))
            for pose in poses:
                cos_h, sin_h = np.cos(pose[:, 2]), np.sin(pose[:, 2])
                for cx in local[:, 0]:
                    centres.append(np.column_stack((pose[:, 0] + cx * cos_h, pose[:, 1] + cx * sin_h)))
                    radii.append(radius)
        if not centres:
            return np.zeros((len(states), 0, 2)), np.zeros(0)
        return np.stack(centres, axis=1), np.asarray(radii)

    def _closeness(self, states: np.ndarray, object_centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """The obstacle constraint's own measure ``(K, n_ego, C)``: below 1 the pair is too close."""
        obs = self.params.obstacles
        centres = circle_centres(states, self.ego_offsets)  # (K, n, 2)
        cos_psi, sin_psi = np.cos(states[:, IPSI])[:, None, None], np.sin(states[:, IPSI])[:, None, None]
        d = object_centres[:, None, :, :] - centres[:, :, None, :]  # (K, n, C, 2)
        d_lon = d[..., 0] * cos_psi + d[..., 1] * sin_psi
        d_lat = -d[..., 0] * sin_psi + d[..., 1] * cos_psi
        lon_min = (self.ego_radius + radii[None, None, :] + obs.longitudinal_margin
                   + obs.time_headway * states[:, IV][:, None, None])
        lat_min = self.ego_radius + radii[None, None, :] + obs.lateral_margin
        return (d_lon / lon_min) ** 2 + (d_lat / lat_min) ** 2

    def _fill_obstacles(self, block: np.ndarray, objects: ObjectList, states: np.ndarray, now: float) -> None:
        layout = self.ocp.layout
        park = states[0, :2] + PARK_DISTANCE
        for i in range(len(self.ego_offsets)):
            for q in range(layout.pairs_per_circle):
                col = layout.slot(i, q)
                block[:, col:col + 2] = park
                block[:, col + 2] = _PARKED_RADIUS
        object_centres, radii = self._object_circles(objects, states, now)
        if radii.size == 0:
            return
        closeness = self._closeness(states, object_centres, radii)
        stages = np.arange(len(states))
        for i in range(len(self.ego_offsets)):
            order = np.argsort(closeness[:, i, :], axis=1)[:, :layout.pairs_per_circle]
            for q in range(order.shape[1]):
                col, pick = layout.slot(i, q), order[:, q]
                block[:, col] = object_centres[stages, pick, 0]
                block[:, col + 1] = object_centres[stages, pick, 1]
                block[:, col + 2] = radii[pick]

    def _stop_before_blocked(self, states: np.ndarray, objects: ObjectList, now: float) -> np.ndarray:
        """A reference guess that runs into an object becomes a guess that brakes to a stop before it.

        Started inside an obstacle, the interior-point iterate tends to leave the lane sideways
        instead of braking (measured: corridor slack of several metres, no convergence); a guess
        that already stops is next to the solution the constraints leave.
        """
        object_centres, radii = self._object_circles(objects, states, now)
        if radii.size == 0:
            return states
        blocked = np.nonzero(np.min(self._closeness(states, object_centres, radii), axis=(1, 2)) < 1.0)[0]
        if blocked.size == 0 or blocked[0] == 0:
            return states
        s_path = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(states[:, IX]), np.diff(states[:, IY])))))
        obs, v0 = self.params.obstacles, max(float(states[0, IV]), 0.0)
        s_stop = max(0.0, s_path[blocked[0]] - obs.longitudinal_margin)
        limits = self.vehicle.limits.ocp
        deceleration = min(max(v0 * v0 / (2.0 * max(s_stop, 1e-3)), 0.5), -limits.acceleration[0])
        t_stop = v0 / deceleration
        t = np.minimum(self.times, t_stop)
        s_new = np.minimum(v0 * t - 0.5 * deceleration * t * t, s_stop)
        guess = states.copy()
        for index in (IX, IY, IPSI):
            guess[:, index] = np.interp(s_new, s_path, states[:, index])
        guess[:, IS] = s_new
        guess[:, IV] = np.where(self.times < t_stop, v0 - deceleration * self.times, 0.0)
        guess[:, IA] = np.where(self.times < t_stop, -deceleration, 0.0)
        guess[0] = states[0]
        return guess

    def _changed_intent(self, reference_states: np.ndarray, output_states: np.ndarray, objects: ObjectList,
                        now: float) -> str | None:
        """Which object the output passes in another order than the reference; None if none."""
        obs = self.params.obstacles
        seen = {}
        for states in (reference_states, output_states):
            for obj, poses in self._objects_ahead(objects, states, now):
                seen.setdefault(obj.id, (obj, poses))
        for obj, poses in seen.values():
            _, radius = covering_circles_local(*object_extent(obj))
            distance = self.ego_radius + radius + obs.lateral_margin
            for hypothesis in poses:
                expected = passage_order(reference_states[:, :2], self.times, hypothesis[:, :2], self.times, distance)
                planned = passage_order(output_states[:, :2], self.times, hypothesis[:, :2], self.times, distance)
                if changed_order(expected, planned):
                    return (f"order of passage with object {obj.id} changed from the reference's "
                            f"{expected.name.lower()} to {planned.name.lower()}")
        return None

    # ------------------------------------------------------------------ outputs

    def _trajectory(self, solution: Solution, now: float, initialization: Initialization) -> Trajectory:
        states, controls = solution.states, solution.controls
        wheelbase = self.vehicle.dimensions.wheelbase
        limits, tolerance = self.vehicle.limits.ocp, self.params.solver.check_tolerance
        # The OCP's bounds are the validator's where they meet (the speed's 0, the braking's -4.5 m/s^2, the
        # jerk's -4 m/s^3): a plan at such a bound would fail the validator's exact check by the solver's
        # round-off (a stop for a yellow light was refused for a jerk of -4.000000006 m/s^3).
        velocity = onto_bounds(states[:, IV], limits.velocity, tolerance)
        steering_angle = onto_bounds(states[:, IDELTA], limits.steering_angle, tolerance)
        return Trajectory(stamp=now, source=TrajectorySource.SUPERVISED, sequence_number=0,
                          initialized_from_vehicle_state=initialization is Initialization.VEHICLE_STATE,
                          t=self.times.copy(), x=states[:, IX], y=states[:, IY], heading=wrap_angle(states[:, IPSI]),
                          velocity=velocity, acceleration=onto_bounds(states[:, IA], limits.acceleration, tolerance),
                          curvature=np.tan(steering_angle) / wheelbase, steering_angle=steering_angle,
                          s=states[:, IS], jerk=onto_bounds(controls[:, 0], limits.jerk, tolerance),
                          steering_rate=onto_bounds(controls[:, 1], limits.steering_rate, tolerance))

    def _corridor_edges(self, corridor: Corridor, states: np.ndarray):
        s = self.route_tracker.last_s
        span = np.linspace(s - 2.0, s + float(states[-1, IS]) + 2 * max(self.ego_offsets), 60)
        profile = corridor.at(span)
        normal = np.column_stack((-np.sin(profile.heading), np.cos(profile.heading)))
        centre = np.column_stack((profile.x, profile.y))
        return centre + normal * profile.left_bound[:, None], centre + normal * profile.right_bound[:, None]

    def _standstill(self, inputs: PlanningInput, corridor: Corridor) -> SupervisionResult:
        """Hold the vehicle where it is: zero speed, acceleration and controls, steering kept."""
        ego, n = inputs.ego, len(self.times)
        states = np.zeros((n, NX))
        states[:, IX], states[:, IY], states[:, IPSI] = ego.pose.x, ego.pose.y, ego.pose.heading
        states[:, IDELTA] = float(np.clip(ego.steering_angle, -self.ocp.delta_max, self.ocp.delta_max))
        zeros = np.zeros(n)
        solution = Solution(states=states, controls=np.zeros((n, 2)), corridor_slack=zeros, obstacle_slack=zeros,
                            w=self.ocp.pack(states, np.zeros((n, 2))), lam_w=np.zeros(self.ocp.n_w),
                            lam_g=np.zeros(self.ocp.n_g), solver_status="standstill (no solve)", iterations=0,
                            converged=True, solve_time=0.0)
        trajectory = self._trajectory(solution, inputs.now, Initialization.VEHICLE_STATE)
        report = check_trajectory(trajectory, vehicle=self.vehicle, params=self.params, corridor=corridor,
                                  objects=inputs.objects, first_point=1, corridor_s_hint=self.route_tracker.last_s)
        result = self._verdict(inputs, inputs.reference.sequence_number, solution, trajectory, report,
                               Initialization.VEHICLE_STATE, 0, 0.0, corridor)
        self._previous = None  # after a standstill the next plan starts from the measured state
        return result

    def _failure(self, inputs: PlanningInput, reference_sequence: int, reason: str,
                 solver_status: str) -> SupervisionResult:
        self._previous = None  # after a failure the next plan starts from the measured state
        report = SupervisionReport(stamp=inputs.now, reference_sequence_number=reference_sequence,
                                   reference_source=reference_source(inputs.reference), output_sequence_number=0, success=False, solver_status=solver_status,
                                   iterations=0, solve_time=0.0, realtime_budget_exceeded=False,
                                   initialization=Initialization.VEHICLE_STATE, max_violation=_zero_groups(),
                                   max_slack=_zero_groups(), reason=reason)
        return SupervisionResult(None, report, None, self.ego_radius, None, None)
