"""The privileged expert driver: what the learned planner is trained to imitate.

It implements the stack's ``Planner`` interface (``plan(PlanningInput)``) and drives like a good
human: up to 1.8 m/s^2, braking at 2.5 m/s^2 for lights, limits and stops, 3 m/s^2 in curves, the
posted limits and never above them, red lights and yellow where it can stop comfortably, and gap
acceptance at junctions (it goes when a 3 s gap allows). Its planning is the safety fallback's
velocity-profile and rule machinery, so its trajectories meet the validator by construction, with
the human parameters of ``config/expert.yaml`` (the fallback itself is deliberately slower:
1 m/s^2, 2 m/s^2 lateral, 6 s gaps) -- and it is privileged: ``ExpertDriver.plan_in(world)``
reads the world's ground truth (the agents' true boxes and the simulator's predictions of their
intended paths, with no sensor delay), not a perceived object list.

``drive_episode`` runs it closed loop in-process, without ROS: the World's plant driven by the
stack's own controller core at the simulator's step, the expert at 10 Hz, every expert
trajectory judged by the switch's validator. Demonstrations come from there
(``planning_learning.expert_data``).

It cuts corners within its lane (``corner_cutting`` in its config; the corridor's line is smoothed
towards each curve's inside, ``planning_common.maps.route_tracker.CornerCutting``), plans a lower
posted limit from 1.5 s before its start (``limit_preview``), which its jerk-limited output would
otherwise overshoot coming out of a slow curve entry, and plans its path for the whole 8 s horizon
(``plan_time``). ``config/expert_v1.yaml`` is the expert without these, frozen: it generated the
shipped model's data (``release.EXPERT_RUN``).

Known limits, measured: no headway model beyond the fallback's object stops and followed
vehicles; README, "Expert demonstrations", has its figures on the shipped scenarios, the
Karlsruhe map and the imported real maps.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from planning_common.maps.stop_lines import RouteStopLines
from planning_common.params import ParameterError, from_mapping, ros_parameters_section
from planning_common.planning import PlanningInput
from planning_common.scene import EgoState
from planning_common.trajectory import Trajectory
from planning_common.vehicle import VehicleParams
from planning_sim.world import World
from safety_fallback_node.core import FallbackOutput, FallbackParams, FallbackPlanner, load_fallback_params

#: The shipped expert configuration: overrides of the fallback's shipped parameters.
EXPERT_CONFIG = Path(__file__).resolve().parent / "config" / "expert.yaml"
#: The expert as it generated the shipped model's data (no corner cutting), frozen for reproduction.
EXPERT_V1_CONFIG = EXPERT_CONFIG.with_name("expert_v1.yaml")
#: v1 stopping its front bumper 1.0 m before a stop line, as a careful human does (the stack: 0.15 m).
EXPERT_V1_LINE_GAP_CONFIG = EXPERT_CONFIG.with_name("expert_v1_line_gap.yaml")

#: s between expert cycles (the learned planner's 10 Hz).
EXPERT_PERIOD = 0.1


def _merge(base: dict, overrides: Mapping, path: str = "") -> dict:
    merged = dict(base)
    for key, value in overrides.items():
        if key not in base:
            raise ParameterError(f"{path}{key}: unknown parameter of the fallback the expert is built on")
        merged[key] = _merge(base[key], value, f"{path}{key}.") if isinstance(value, Mapping) else value
    return merged


def load_expert_params(path: str | Path = EXPERT_CONFIG) -> FallbackParams:
    """The fallback's shipped parameters with the expert's overrides from ``path``, range-checked."""
    document = yaml.safe_load(Path(path).read_text())
    section = ros_parameters_section(document, source=str(path))
    if set(section) != {"safety_fallback"}:
        raise ParameterError(f"{path}: expected one section 'safety_fallback', got {sorted(section)}")
    base = dataclasses.asdict(load_fallback_params())
    return from_mapping(FallbackParams, _merge(base, section["safety_fallback"]))


class ExpertDriver:
    """The expert behind the ``Planner`` interface."""

    def __init__(self, hdmap, params: FallbackParams | None = None, vehicle: VehicleParams | None = None) -> None:
        self.params = params or load_expert_params()
        self._planner = FallbackPlanner(hdmap, self.params, vehicle)

    def plan(self, inputs: PlanningInput) -> FallbackOutput:
        return self._planner.plan(inputs)

    def plan_in(self, world: World) -> FallbackOutput:
        """One cycle on the world's ground truth, now."""
        return self.plan(PlanningInput(now=world.time, ego=world.ego_state(), objects=world.privileged_objects(),
                                       lights=world.traffic_lights(), route=world.route(), lockstep=True))


@dataclass
class Episode:
    """One closed-loop drive of the expert."""

    summary: dict
    ego: list[EgoState] = field(default_factory=list)  # at every expert cycle
    objects: list = field(default_factory=list)  # ObjectList at every expert cycle
    lights: list = field(default_factory=list)  # TrafficLightStates at every expert cycle
    plans: list[Trajectory | None] = field(default_factory=list)  # the expert's trajectory of each cycle
    cycles: int = 0
    valid_cycles: int = 0  # cycles whose trajectory the validator accepted
    fallback_cycles: int = 0  # cycles the expert's was refused and the fallback's drove, as the switch would
    failures: dict[str, int] = field(default_factory=dict)  # validator check -> cycles it failed
    first_failures: dict[str, str] = field(default_factory=dict)  # validator check -> (time, its first message)

    @property
    def valid_share(self) -> float:
        return self.valid_cycles / self.cycles if self.cycles else 0.0


def drive_episode(world: World, expert: ExpertDriver | None = None, *,
                  perturb: Any = None, fallback: bool = True) -> Episode:
    """Drive ``world``'s scenario to its end with the expert, in-process.

    A cycle whose expert trajectory the validator refuses is driven on the safety fallback's
    trajectory of that cycle where the validator accepts it (``fallback``; as the switch would),
    else on the last accepted one; ``Episode.fallback_cycles`` counts them, and ``plans`` holds
    None for them (no demonstration there). ``perturb(world, time)``, if given, is called before
    every expert cycle and may displace the ego (recovery data: ``planning_learning.expert_data``)."""
    from ackermann_controller_node.core import AckermannController, ControllerInputs, load_controller_file
    from trajectory_switch_node import load_node_parameters
    from trajectory_switch_node.validator import TrajectoryValidator, ValidationContext

    vehicle = world.vehicle
    expert = expert or ExpertDriver(world.hdmap, vehicle=vehicle)
    controller = AckermannController(load_controller_file().controller, vehicle)
    validator = TrajectoryValidator(load_node_parameters().validator, vehicle.limits.validator, vehicle.dimensions)
    stop_lines = RouteStopLines(world.hdmap, world.route(), vehicle.dimensions.rear_axle_to_front_bumper)
    backup = ExpertDriver(world.hdmap, load_fallback_params(), vehicle) if fallback else None
    episode = Episode(summary={})
    step = world.step_ns / 1e9
    per_cycle = max(1, round(EXPERT_PERIOD / step))
    trajectory, previous = None, None
    k = 0
    while not world.finished():
        if k % per_cycle == 0:
            if perturb is not None:
                perturb(world, world.time)
            output = expert.plan_in(world)
            ego, objects, lights = world.ego_state(), world.objects(), world.traffic_lights()
            episode.cycles += 1
            context = ValidationContext(world.time, ego, objects, previous, lights, stop_lines)
            accepted = False
            if output.trajectory is not None:
                result = validator.validate(output.trajectory, context)
                accepted = result.valid
                if accepted:
                    episode.valid_cycles += 1
                    previous = trajectory = output.trajectory
                for failure in result.critical_failures:
                    episode.failures[failure.name] = episode.failures.get(failure.name, 0) + 1
                    episode.first_failures.setdefault(failure.name, f"t = {world.time:.1f} s: {failure.message}")
            if not accepted and backup is not None:
                safe = backup.plan_in(world).trajectory
                if safe is not None and validator.validate(safe, context).valid:
                    previous = trajectory = safe
                    episode.fallback_cycles += 1
            episode.ego.append(ego)
            episode.objects.append(objects)
            episode.lights.append(lights)
            episode.plans.append(output.trajectory if accepted else None)
        command = controller.step(ControllerInputs(world.time, trajectory, world.ego_state()), step)
        world.apply_command(command.acceleration, command.steering_angle)
        world.step()
        k += 1
    episode.summary = world.summary()
    return episode


def minimum_time_to_goal(world: World, *, lateral_acceleration: float | None = None) -> float:
    """The least time (s) from the scenario's start to a stop at its goal that the posted limits and
    the OCP's bounds allow along the route's reference line: the speed at most the limit and
    sqrt(a_lat / |curvature|), accelerating and braking at the OCP's bounds (a forward and a
    backward pass on a 0.5 m grid). What the expert's lap is compared with."""
    limits = world.vehicle.limits.ocp
    a_lat = lateral_acceleration if lateral_acceleration is not None else limits.lateral_acceleration[1]
    corridor = world.corridor
    s = np.arange(corridor.start_s, corridor.goal_s, 0.5)
    s = np.append(s, corridor.goal_s)
    profile = corridor.at(s)
    cap = np.minimum(profile.speed_limit, np.sqrt(a_lat / np.maximum(np.abs(profile.curvature), 1e-9)))
    cap = np.minimum(cap, limits.velocity[1])
    v = cap.copy()
    v[0] = min(v[0], world.scenario.ego.velocity)
    ds = np.diff(s)
    for k in range(1, len(s)):  # accelerating at the OCP's most
        v[k] = min(v[k], math.sqrt(v[k - 1] ** 2 + 2.0 * limits.acceleration[1] * ds[k - 1]))
    v[-1] = 0.0
    for k in range(len(s) - 2, -1, -1):  # braking at its most, to rest at the goal
        v[k] = min(v[k], math.sqrt(v[k + 1] ** 2 - 2.0 * limits.acceleration[0] * ds[k]))
    mean = 0.5 * (v[1:] + v[:-1])
    return float(np.sum(ds / np.maximum(mean, 1e-3)))


__all__ = ["EXPERT_CONFIG", "EXPERT_V1_CONFIG", "Episode", "ExpertDriver", "drive_episode", "load_expert_params", "minimum_time_to_goal"]
