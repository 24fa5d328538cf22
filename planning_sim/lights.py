"""Traffic-light programs: the state of every signal of a map at any simulation time.

Program
    A light's program is a cyclic list of phases (a ``scene.LightState`` and a
    duration in s) with an ``offset`` (s): at simulation time ``t`` the light
    is at position ``(t + offset) mod cycle`` of its program, where ``cycle``
    is the sum of the phase durations. So ``offset = 0`` starts the first
    phase at ``t = 0``, and ``offset = 5`` starts the run 5 s into the program.
    A one-phase program is a light that never changes.

Time
    Everything is computed in integer nanoseconds (durations and offsets are
    rounded to the nearest ns once, when the program is built), so the state at
    a given ``time_ns`` never depends on floating-point accumulation: two
    worlds at the same step always agree, and a phase boundary falls on the
    same step in every run.

Lights without a program
    Every traffic-light regulatory element of the map that the scenario does
    not program shows ``DEFAULT_STATE`` (GREEN), or the scenario's
    ``traffic_light_default``. GREEN, not UNKNOWN or OFF: planners stop for a
    light they cannot read, and a scenario about something else (lane
    following, a pedestrian) should not turn into a red-light scenario because
    it did not mention a signal. Scenarios that need a light to stop traffic
    program it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

from planning_common.scene import LightState, TrafficLight, TrafficLightStates

NS_PER_S = 1_000_000_000

#: What an unprogrammed signal shows (see the module docstring).
DEFAULT_STATE = LightState.GREEN


def seconds_to_ns(seconds: float) -> int:
    """Seconds to integer nanoseconds, rounded to the nearest ns."""
    return round(seconds * NS_PER_S)


@dataclass(frozen=True)
class Phase:
    """One phase of a program."""

    state: LightState
    duration: float  # s, > 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "state", LightState(self.state))
        if not (math.isfinite(self.duration) and seconds_to_ns(self.duration) > 0):
            raise ValueError(f"phase duration must be positive and finite, got {self.duration}")


@dataclass(frozen=True)
class LightProgram:
    """The cyclic program of one signal (a traffic-light regulatory element)."""

    regulatory_element_id: int
    phases: tuple[Phase, ...]
    offset: float = 0.0  # s, the program position at t = 0

    def __post_init__(self) -> None:
        if not self.phases:
            raise ValueError("a light program needs at least one phase")
        if not math.isfinite(self.offset):
            raise ValueError(f"program offset must be finite, got {self.offset}")
        ends, total = [], 0
        for phase in self.phases:
            total += seconds_to_ns(phase.duration)
            ends.append(total)
        object.__setattr__(self, "_phase_ends_ns", tuple(ends))

    @property
    def cycle(self) -> float:
        """Length of one cycle (s)."""
        return self._phase_ends_ns[-1] / NS_PER_S

    def state_at_ns(self, time_ns: int) -> LightState:
        """The state at simulation time ``time_ns`` (integer ns); a phase includes its start, not its end."""
        ends = self._phase_ends_ns
        position = (int(time_ns) + seconds_to_ns(self.offset)) % ends[-1]  # Python's % is never negative here
        for phase, end in zip(self.phases, ends):
            if position < end:
                return phase.state
        raise AssertionError("unreachable: position is below the cycle length")

    def state_at(self, time: float) -> LightState:
        """The state at simulation time ``time`` (s)."""
        return self.state_at_ns(seconds_to_ns(time))


class LightSchedule:
    """The states of all signals of a map over time: programmed ones follow their
    program, the others show ``default``."""

    def __init__(self, regulatory_element_ids: Iterable[int], programs: Iterable[LightProgram] = (),
                 default: LightState = DEFAULT_STATE) -> None:
        self.regulatory_element_ids = tuple(sorted(set(int(i) for i in regulatory_element_ids)))
        self.default = LightState(default)
        self.programs: dict[int, LightProgram] = {}
        known = set(self.regulatory_element_ids)
        for program in programs:
            if program.regulatory_element_id not in known:
                raise ValueError(f"program for {program.regulatory_element_id}, which is not a traffic light here")
            if program.regulatory_element_id in self.programs:
                raise ValueError(f"two programs for traffic light {program.regulatory_element_id}")
            self.programs[program.regulatory_element_id] = program

    def state(self, regulatory_element_id: int, time_ns: int) -> LightState:
        """One signal's state at ``time_ns``; UNKNOWN for an id that is no signal of the map."""
        program = self.programs.get(regulatory_element_id)
        if program is not None:
            return program.state_at_ns(time_ns)
        return self.default if regulatory_element_id in self.regulatory_element_ids else LightState.UNKNOWN

    def states(self, time_ns: int) -> TrafficLightStates:
        """Every signal of the map at ``time_ns``, by ascending id, stamped in s."""
        return TrafficLightStates(stamp=time_ns / NS_PER_S, lights=tuple(
            TrafficLight(i, self.state(i, time_ns)) for i in self.regulatory_element_ids))


#: States in which the stop line of a signal must not be crossed. RED_YELLOW
#: ("prepare to go", German signals) still forbids entering; YELLOW does not
#: forbid it when stopping safely is no longer possible, so it is legal.
STOP_STATES = frozenset({LightState.RED, LightState.RED_YELLOW})


__all__ = ["DEFAULT_STATE", "LightProgram", "LightSchedule", "NS_PER_S", "Phase", "STOP_STATES", "seconds_to_ns"]
