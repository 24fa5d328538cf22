"""The deterministic simulated world the simulator node steps: ego plant, agents, lights, metrics.

``World(scenario)`` holds everything of one run. Time is an integer number of
nanoseconds (``time_ns``, from 0 at the scenario start), advanced by a fixed
``WorldParams.step_ns`` (20 ms) per :meth:`World.step`; nothing depends on
wall-clock time or on randomness, so two worlds built from the same scenario
and given the same commands produce bit-identical states.

One step (``step``), from time t to t + dt:

1. every body (ego and agents) at t is put into one ``agents.TrafficView``,
   and the all-way-stop arrival order is updated from it;
2. the plant integrates the latest command (``apply_command``; ``None`` =
   that actuator gets no command, see ``vehicle_model``) over dt;
3. every agent advances from the same view (so agents react to each other
   and to the ego with one step of delay, like the planners do);
4. the time becomes t + dt and the metrics take the new state: agent boxes,
   progress along the route, red-light violation, goal.

What the node reads (it decides the rates; the World computes lazily):
``ego_state()`` (cheap, 50 Hz), ``objects()`` (ground truth plus predicted
paths from ``planning_common.prediction.predict_objects`` with the map,
computed once per time step however often it is called; 10 Hz), and
``traffic_lights()`` (every signal of the map). The ego is never among the
objects.

Definitions
    goal reached: the rear axle within ``ego.goal_tolerance`` m of the goal
    position (heading not checked); the first such step is the metrics' goal
    time.
    red-light violation: the front-bumper centre crosses (``metrics.crossed_stop_line``)
    the stop line of a traffic light on the ego's route while that light was
    RED or RED_YELLOW at the start of the step (``lights.STOP_STATES``;
    YELLOW is legal).
    finished: the scenario duration has elapsed, or the goal was reached and
    then the ego stood still (speed <= ``standstill_speed``) or
    ``goal_hold_time`` s passed (a planner that drives on past its goal still
    ends the run). A collision does not end the run.
"""

from __future__ import annotations

import math
import time as wallclock
from dataclasses import dataclass, replace

import lanelet2
import numpy as np
from lanelet2.core import BasicPoint2d

from planning_common.geometry import box_corners, vehicle_box
from planning_common.maps import StopKind, TrafficLightRule
from planning_common.params import parameter
from planning_common.prediction import PredictionParams, predict_objects
from planning_common.scene import EgoState, ObjectClass, ObjectList, PredictedPath, Route, TrafficLightStates
from planning_common.vehicle import VehicleParams, load_vehicle
from planning_sim.agents import (EGO_ID, ArrivalBook, Body, PathFrame, PedestrianAgent, TrafficView, build_agent,
                                 junction_at, priority_arrivals)
from planning_sim.conflicts import PassageLog, conflict_zones
from planning_sim.lights import NS_PER_S, STOP_STATES, LightSchedule, seconds_to_ns
from planning_sim.metrics import AgentBox, RunMetrics, StandstillLog, crossed_stop_line
from planning_sim.scenario import Fault, Scenario, load_map, load_shipped_scenario
from planning_sim.vehicle_model import PlantState, VehicleModel, VehicleModelParams

#: How far (m) behind and ahead of its last arc length the ego's progress is searched; a
#: window, so that a route that passes the same place twice (a lap) is followed, not jumped.
_PROGRESS_WINDOW = (10.0, 60.0)

#: Stop lines farther than this (m) from the front bumper are not tested for a crossing.
_STOP_LINE_RANGE = 25.0

#: ns between the samples of the ego's drive in the summary (``ego_track``: t, x, y, velocity, acceleration).
TRACK_PERIOD_NS = 200_000_000


@dataclass(frozen=True)
class WorldParams:
    step_ns: int = parameter(20_000_000, unit="ns", low=1_000_000, high=100_000_000,
                             description="simulation step (20 ms: the ego-state rate)")
    goal_hold_time: float = parameter(5.0, unit="s", low=0.0, high=600.0,
                                      description="after reaching the goal, the run ends at standstill or after this")
    standstill_speed: float = parameter(0.05, unit="m/s", low=0.0, high=1.0,
                                        description="at or below this the ego counts as stopped")
    agent_lookahead: float = parameter(120.0, unit="m", low=10.0, high=500.0,
                                       description="how far ahead lane followers react to bodies and stop lines")
    plant: VehicleModelParams = VehicleModelParams()  # initial_state is replaced by the scenario's
    prediction: PredictionParams = PredictionParams()


@dataclass(frozen=True)
class _RouteLight:
    s: float  # m, along the ego corridor
    regulatory_element_id: int
    line: np.ndarray  # m, (N, 2)

#: A displaced ego is made faster only up to this share of the posted limit (``World.displace_ego``).
DISPLACED_SPEED_SHARE = 0.9


class World:
    """One scenario run (see the module docstring)."""

    def __init__(self, scenario: Scenario, *, vehicle: VehicleParams | None = None,
                 params: WorldParams | None = None) -> None:
        self.scenario = scenario
        self.params = params or WorldParams()
        self.vehicle = vehicle or load_vehicle()
        self.hdmap = load_map(scenario.map)
        ego = scenario.ego
        self.plan = self.hdmap.plan_route(ego.start, ego.goal)
        #: The ego route's corridor: progress is measured along its reference line.
        self.corridor = self.hdmap.corridor(self.plan)
        self._route = self.plan.to_route(stamp=0.0)
        self._frame = PathFrame(self.corridor.reference)
        self._lights = LightSchedule((r.id for r in self.hdmap.regulatory_elements(TrafficLightRule)),
                                     scenario.traffic_lights, scenario.traffic_light_default)
        self._route_lights = tuple(
            _RouteLight(stop.s, stop.regulatory_element_id,
                        self.hdmap.stop_line(stop.regulatory_element_id, stop.lanelet_id))
            for stop in self.corridor.stops if stop.kind == StopKind.TRAFFIC_LIGHT)
        self._all_way_stops = tuple(stop for stop in self.corridor.stops if stop.kind == StopKind.ALL_WAY_STOP)
        #: The junctions behind the ego route's yield and all-way-stop lines: the right-of-way check.
        self._junctions = tuple(junction_at(self.hdmap, self.corridor.lanelet_ids, stop) for stop in self.corridor.stops
                                if stop.kind in (StopKind.YIELD, StopKind.ALL_WAY_STOP))
        self._agents = tuple(build_agent(spec, self.hdmap, lookahead=self.params.agent_lookahead)
                             for spec in scenario.agents)
        self._arrivals = ArrivalBook()
        start = PlantState(x=ego.start.x, y=ego.start.y, heading=ego.start.heading, velocity=ego.velocity)
        self._plant = VehicleModel(replace(self.params.plant, initial_state=start), self.vehicle)
        self._dims = self.vehicle.dimensions
        self.metrics = RunMetrics(self._dims)
        self.passages = PassageLog(conflict_zones(self.hdmap, self._route.lanelet_ids))
        self.standstills = StandstillLog()
        self.time_ns = 0
        self._duration_ns = seconds_to_ns(scenario.duration)
        self._command: tuple[float | None, float | None] = (None, None)
        self._s = self.corridor.start_s
        # Rear-axle offset from the route's reference line, for the tracking-error RMS.
        self._lateral_squares, self._lateral_samples = 0.0, 0
        self._max_speed = 0.0  # m/s
        # The ego's drive, every TRACK_PERIOD s: the suite report's paths and speed plots.
        self._track: list[tuple[float, float, float, float, float]] = []  # t, x, y, v, a
        self._objects: tuple[int, ObjectList] | None = None
        self._record_metrics(crossed_red_light=False)

    # ------------------------------------------------------------ time

    @property
    def time(self) -> float:
        """Simulation time (s)."""
        return self.time_ns / NS_PER_S

    @property
    def step_ns(self) -> int:
        return self.params.step_ns

    # ------------------------------------------------------------ inputs

    def apply_command(self, acceleration: float | None, steering_angle: float | None) -> None:
        """Set the actuator requests (m/s^2, rad) held from now on; None: that actuator receives
        no command. Raises ValueError for NaN or infinity (the node must reject such frames)."""
        for name, value in (("acceleration", acceleration), ("steering_angle", steering_angle)):
            if value is not None and not math.isfinite(value):
                raise ValueError(f"{name} request must be finite or None, got {value}")
        self._command = (acceleration, steering_angle)

    def observe_selected(self, trajectory) -> None:
        """The stack selected ``trajectory`` (``planning_common.trajectory.Trajectory``): the plan its
        standstills are measured against (``metrics.StandstillLog``)."""
        self.standstills.plan(trajectory)

    # ------------------------------------------------------------ stepping

    def step(self) -> None:
        """Advance plant, agents, lights and metrics by one step (see the module docstring)."""
        dt_ns = self.params.step_ns
        view = TrafficView(self.time_ns, self.bodies(include_ego=True), self._lights, self.hdmap, self._arrivals)
        self._record_arrivals(view)
        front_before = self.metrics.front_bumper(self.ego_state())
        front_s_before = self._s + self._dims.rear_axle_to_front_bumper
        stop_lights = {light.regulatory_element_id for light in self._route_lights
                       if self._lights.state(light.regulatory_element_id, self.time_ns) in STOP_STATES}
        self._plant.step(*self._command, dt=dt_ns / NS_PER_S)
        for agent in self._agents:
            agent.advance(view, dt_ns)
        self.time_ns += dt_ns
        self._objects = None
        crossed = False
        if stop_lights:
            front_after = self.metrics.front_bumper(self.ego_state())
            ahead = self._s + self._dims.rear_axle_to_front_bumper
            crossed = any(crossed_stop_line(light.line, front_before, front_after)
                          for light in self._route_lights if light.regulatory_element_id in stop_lights
                          and abs(light.s - ahead) <= _STOP_LINE_RANGE)
        self._record_metrics(crossed_red_light=crossed)
        front_s_after = self._s + self._dims.rear_axle_to_front_bumper
        for junction in self._junctions:
            if front_s_before < junction.stop.s <= front_s_after:
                self._judge_right_of_way(junction, view)

    def _judge_right_of_way(self, junction, view: TrafficView) -> None:
        """The ego's front bumper crossed ``junction``'s line in this step (``view``: the step's start). Before
        a yield line it must not go ahead of a vehicle with priority that is about to arrive (within
        ``MetricsParams.right_of_way_gap`` s); before an all-way stop, of one that arrived there before it."""
        rule_id = junction.stop.regulatory_element_id
        if junction.stop.kind == StopKind.ALL_WAY_STOP:
            first = self._arrivals.first(rule_id)
            if first is not None and first != EGO_ID:
                self.metrics.add_right_of_way_violation(self.time, rule_id, first, None)
            return
        gap = self.metrics.params.right_of_way_gap
        arrivals = [(t, agent) for agent, t in priority_arrivals(junction, view, EGO_ID) if t < gap]
        if arrivals:
            seconds, agent = min(arrivals)
            self.metrics.add_right_of_way_violation(self.time, rule_id, agent, seconds)

    def _record_arrivals(self, view: TrafficView) -> None:
        for agent in self._agents:
            agent.record_arrivals(self._arrivals, view.time_ns)
        ego = self._plant.state
        front_s = self._s + self._dims.rear_axle_to_front_bumper
        for stop in self._all_way_stops:
            self._arrivals.record(stop.regulatory_element_id, EGO_ID, stop.s - front_s, ego.velocity, view.time_ns)

    def _record_metrics(self, *, crossed_red_light: bool) -> None:
        ego = self.ego_state()
        low, high = _PROGRESS_WINDOW
        s, lateral = self._frame.project([(ego.pose.x, ego.pose.y)], self._s - low, self._s + high)
        self._s = float(s[0])
        self._lateral_squares += float(lateral[0]) ** 2
        self._lateral_samples += 1
        self._max_speed = max(self._max_speed, ego.velocity)
        if self.time_ns % TRACK_PERIOD_NS == 0:
            self._track.append((self.time, ego.pose.x, ego.pose.y, ego.velocity, ego.acceleration))
        goal = self.scenario.ego.goal
        at_goal = math.hypot(ego.pose.x - goal.x, ego.pose.y - goal.y) <= self.scenario.ego.goal_tolerance
        agents = [AgentBox(b.id, b.object_class, b.box, b.velocity) for b in self.bodies()]
        self.passages.update(self.time, self.metrics.ego_box(ego), [(a.id, a.box) for a in agents])
        corners = self._corner_lanelets(ego)  # once per step: lane departure, and a collision's fault
        self.metrics.update(ego, agents, progress=self._s, crossed_red_light=crossed_red_light, goal_reached=at_goal,
                            time=self.time, speed_limit=float(self.corridor.at(self._s).speed_limit[0]),
                            in_lane=lambda: self._within_one_lane(corners), off_lanes=not all(corners))
        front = self._s + self._dims.rear_axle_to_front_bumper
        nearest = min(self._route_lights, key=lambda light: abs(light.s - front), default=None)
        line = None if nearest is None or abs(nearest.s - front) > _STOP_LINE_RANGE else (
            nearest.regulatory_element_id, nearest.s - front)
        self.standstills.update(self.time, ego, line)

    def displace_ego(self, lateral: float, heading: float, speed_factor: float) -> None:
        """Move the ego ``lateral`` m to its left, turn it by ``heading`` rad and scale its speed
        (recovery data: a demonstration of coming back from where a learner drifts to). A faster
        speed stays below ``DISPLACED_SPEED_SHARE`` of the posted limit where the ego is: a
        displacement must not make the demonstration speed (an ego displaced to the limit while
        accelerating overshot it by 5 % before its plan caught up)."""
        state = self._plant.state
        x = state.x - lateral * math.sin(state.heading)
        y = state.y + lateral * math.cos(state.heading)
        velocity = max(0.0, state.velocity * speed_factor)
        if speed_factor > 1.0:
            limit = DISPLACED_SPEED_SHARE * float(self.corridor.at(self._s).speed_limit[0])
            velocity = min(velocity, max(state.velocity, limit))
        self._plant.reset(replace(state, x=x, y=y, heading=state.heading + heading, velocity=velocity))

    def _corner_lanelets(self, ego: EgoState) -> list[set[int]]:
        """Per corner of the ego's box, the drivable lanelets it lies in."""
        layer = self.hdmap.lanelet_map.laneletLayer
        return [{int(ll.id) for d, ll in lanelet2.geometry.findWithin2d(layer, BasicPoint2d(float(c[0]), float(c[1])), 0.0)
                 if self.hdmap.traffic_rules.canPass(ll)} for c in box_corners(self.metrics.ego_box(ego))]

    def on_drivable_lanes(self, ego: EgoState) -> bool:
        """Whether every corner of the ego's box lies on a drivable lanelet (lane departure otherwise)."""
        return all(self._corner_lanelets(ego))

    def within_one_lane(self, ego: EgoState) -> bool:
        """Whether the ego's box lies within one lane: every corner inside a drivable lanelet, and
        the corners' lanelets one after another (not side by side: a lane change; not none: off
        its lane). What a lateral collision's fault depends on (``metrics``)."""
        return self._within_one_lane(self._corner_lanelets(ego))

    def _within_one_lane(self, under: list[set[int]]) -> bool:
        """``within_one_lane`` from the lanelets under each corner (``_corner_lanelets``)."""
        if not all(under):
            return False
        layer, graph = self.hdmap.lanelet_map.laneletLayer, self.hdmap.routing_graph

        def in_line(a: int, b: int) -> bool:  # one after the other, no lane change between them
            return a == b or any(graph.shortestPath(layer[u], layer[v], 0, False) is not None
                                 for u, v in ((a, b), (b, a)))

        return all(any(in_line(a, b) for a in first for b in second) for first in under for second in under)

    # ------------------------------------------------------------ outputs

    def ego_state(self) -> EgoState:
        """The ego as the environment model reports it (rear-axle pose), stamped now."""
        return self._plant.ego_state(self.time)

    def ego_body(self) -> Body:
        """The ego's box and motion, as the agents see it."""
        state = self.ego_state()
        d = self._dims
        box = vehicle_box(state.pose, d.rear_axle_to_front_bumper, d.rear_axle_to_rear_bumper, d.width)
        return Body(EGO_ID, ObjectClass.CAR, box, d.height, state.velocity, state.acceleration)

    def bodies(self, *, include_ego: bool = False) -> tuple[Body, ...]:
        """Every present agent's ground-truth body now (the ego first when included)."""
        agents = tuple(agent.body for agent in self._agents if agent.body is not None)
        return (self.ego_body(), *agents) if include_ego else agents

    def objects(self) -> ObjectList:
        """Ground-truth objects with predicted paths, stamped now (computed once per step)."""
        if self._objects is None or self._objects[0] != self.time_ns:
            truth = ObjectList(stamp=self.time, objects=tuple(b.tracked_object() for b in self.bodies()))
            self._objects = (self.time_ns, predict_objects(truth, self.hdmap, self.params.prediction))
        return self._objects[1]

    def privileged_objects(self) -> ObjectList:
        """``objects()`` with what only the simulation knows, for the expert driver: a pedestrian
        waiting at the start of its walk is predicted to set off now (a careful driver expects
        it), along its real path at its real pace."""
        base = self.objects()
        waiting = {agent.spec.id: agent for agent in self._agents
                   if isinstance(agent, PedestrianAgent) and agent.body is not None and not agent.trigger.fired}
        if not waiting:
            return base
        p = self.params.prediction
        steps = np.arange(round(p.horizon / p.time_step) + 1) * p.time_step
        objects = []
        for obj in base.objects:
            agent = waiting.get(obj.id)
            if agent is not None:
                along = np.minimum(agent.s + agent.walking_speed * steps, agent.frame.length)
                poses = np.array([agent.frame.pose_at(float(a)) for a in along])
                obj = replace(obj, predicted_paths=(PredictedPath(1.0, p.time_step, poses),))
            objects.append(obj)
        return replace(base, objects=tuple(objects))

    def traffic_lights(self) -> TrafficLightStates:
        """Every signal of the map now."""
        return self._lights.states(self.time_ns)

    def route(self) -> Route:
        """The ego's route (stamped at the scenario start, when it was planned)."""
        return self._route

    def active_faults(self, time_s: float) -> tuple[Fault, ...]:
        """The scenario's faults active at ``time_s`` (s), in file order."""
        return tuple(fault for fault in self.scenario.faults if fault.active(time_s))

    @property
    def progress(self) -> float:
        """Arc length (m) of the ego's rear axle along the route corridor."""
        return self._s

    # ------------------------------------------------------------ the end

    def finish_reason(self) -> str | None:
        """Why the run is over ("duration", "goal"), or None while it is not."""
        if self.time_ns >= self._duration_ns:
            return "duration"
        goal_time = self.metrics.goal_time
        if goal_time is not None and (self._plant.state.velocity <= self.params.standstill_speed
                                      or self.time - goal_time >= self.params.goal_hold_time):
            return "goal"
        return None

    def finished(self) -> bool:
        return self.finish_reason() is not None

    def summary(self) -> dict:
        """Scenario, time, metrics and verdict; JSON-serialisable. ``missed_deadlines`` is None
        here: the lock-step bookkeeping is the node's, which fills it in."""
        evaluation = self.metrics.evaluate(self.scenario.success)
        return {
            "scenario": self.scenario.name,
            "map": self.hdmap.map_id,
            "seed": self.scenario.seed,
            "sim_time": self.time,
            "duration": self.scenario.duration,
            "finished": self.finish_reason(),
            "success": evaluation.success,
            "failures": [str(failure) for failure in evaluation.failures],
            "metrics": {**self.metrics.summary(), **self.standstills.summary(),
                        "conflict_passages": self.passages.summary()},
            "max_speed": self._max_speed,
            "final_speed": self._plant.state.velocity,
            "lateral_error_rms": math.sqrt(self._lateral_squares / self._lateral_samples) if self._lateral_samples else None,
            "missed_deadlines": None,
            "ego_track": {key: [round(float(sample[k]), 3) for sample in self._track]
                          for k, key in enumerate(("t", "x", "y", "velocity", "acceleration"))},
        }


def bench_world(scenario: str | Scenario, *, params: WorldParams | None = None) -> float:
    """Wall time (s) to run a scenario (a shipped one's name, or a Scenario) until ``finished()``
    -- its duration, or the goal -- in-process, driven by the ``reference_driver`` (a stand-in
    for the stack) and reading the world at the node's rates: ego state every step, objects and
    traffic lights at 10 Hz."""
    from planning_sim.reference_driver import ReferenceDriver

    world = World(load_shipped_scenario(scenario) if isinstance(scenario, str) else scenario, params=params)
    driver = ReferenceDriver(world.corridor, world.vehicle)
    period_ns = 100_000_000
    objects, lights = None, None
    started = wallclock.perf_counter()
    while not world.finished():
        if world.time_ns % period_ns == 0:
            objects, lights = world.objects(), world.traffic_lights()
        world.apply_command(*driver.command(world.ego_state(), objects, lights))
        world.step()
    return wallclock.perf_counter() - started


__all__ = ["World", "WorldParams", "bench_world"]
