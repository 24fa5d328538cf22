"""Parameters of the trajectory supervision (one frozen dataclass tree, loaded from YAML).

The shipped values are in ``config/params.yaml``; :func:`load_supervision_params`
reads that file (or another with the same layout) and names any bad value.
Vehicle dimensions and the OCP's bounds come from ``planning_common/config/vehicle.yaml``
(the ``ocp`` limit set), not from here.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path

from planning_common.params import load_parameters, parameter
from planning_common.freshness import future_tolerance_parameter
from planning_common.maps.route_tracker import LANE_CHANGE_TIME


class SolverKind(str, enum.Enum):
    """The NLP solvers behind the one ``solver.kind`` parameter (both ship with CasADi's wheel).

    Member names are the YAML spelling.
    """

    fatrop = "fatrop"  # structure-exploiting interior point (stage-wise Riccati), primal warm start only
    ipopt = "ipopt"  # general interior point with MUMPS, primal and dual warm start


@dataclass(frozen=True)
class CostWeights:
    """Weights ``w_i`` of the normalised residuals (the authors' current values)."""

    lateral: float = parameter(0.02, unit="-", low=0.0, high=1e3, description="lateral deviation from the reference")
    overspeed: float = parameter(0.3, unit="-", low=0.0, high=1e3, description="velocity above the reference")
    underspeed: float = parameter(0.1, unit="-", low=0.0, high=1e3, description="velocity below the reference")
    lateral_acceleration: float = parameter(0.15, unit="-", low=0.0, high=1e3, description="a_n = v psi_dot")
    acceleration_positive: float = parameter(0.2, unit="-", low=0.0, high=1e3, description="a > 0")
    acceleration_negative: float = parameter(0.1, unit="-", low=0.0, high=1e3, description="a < 0")
    lateral_jerk: float = parameter(0.2, unit="-", low=0.0, high=1e3, description="j_n = a psi_dot + v psi_ddot")
    jerk_positive: float = parameter(0.1, unit="-", low=0.0, high=1e3, description="j > 0")
    jerk_negative: float = parameter(0.15, unit="-", low=0.0, high=1e3, description="j < 0")
    steering_rate: float = parameter(0.1, unit="-", low=0.0, high=1e3, description="alpha")
    terminal_heading: float = parameter(3.0, unit="-", low=0.0, high=1e3, description="wrap(psi_N - psi_ref)")
    horizon_factor: float = parameter(1.0, unit="-", low=0.5, high=1.5,
                                      description="q in q_k = q^k on the tracking and acceleration terms")


@dataclass(frozen=True)
class ResidualScales:
    """Each residual is divided by its scale before weighting."""

    lateral: float = parameter(0.5, unit="m", low=1e-3, high=100.0, description="lateral deviation")
    min_velocity: float = parameter(2.78, unit="m/s", low=0.1, high=50.0,
                                    description="velocity residual scale is max(v_ref, this)")
    acceleration: float = parameter(3.0, unit="m/s^2", low=1e-3, high=100.0, description="a, a_n")
    jerk: float = parameter(3.0, unit="m/s^3", low=1e-3, high=100.0, description="j, j_n")
    steering_rate: float = parameter(0.35, unit="rad/s", low=1e-3, high=10.0, description="alpha")
    heading: float = parameter(1.0, unit="rad", low=1e-3, high=10.0, description="terminal heading")


@dataclass(frozen=True)
class CorridorParams:
    """Drivable space: every ego covering circle stays inside the route corridor."""

    margin: float = parameter(0.1, unit="m", low=0.0, high=2.0, description="circle edge to corridor edge")
    # Measured on the hybrid demo: 41 of 52 supervision failures in its first 35 s were the independent check
    # finding a circle 0.1-1.6 mm inside the margin (tolerance 0.1 mm), in turns, where the OCP's second-order
    # model of the corridor's edges around the guess is off by about that much at the solution.
    ocp_allowance: float = parameter(0.01, unit="m", low=0.0, high=0.2,
                                     description="the OCP keeps this much more than margin (its edges are a local "
                                                 "model, exact at the guess only); corridor slack up to it is not "
                                                 "counted, since the independent check still holds the margin")
    slack_l1: float = parameter(100.0, unit="1/m", low=0.0, high=1e6, description="exact-penalty (L1) weight")
    slack_l2: float = parameter(10.0, unit="1/m^2", low=0.0, high=1e6, description="small quadratic slack weight")


@dataclass(frozen=True)
class ObstacleParams:
    """Ellipse distances between ego and object covering circles at every stage."""

    max_objects: int = parameter(5, unit="objects", low=0, high=30,
                                 description="nearest objects ahead considered (slots of the problem)")
    pairs_per_ego_circle: int = parameter(4, unit="pairs", low=1, high=30,
                                          description="object circles constrained against each ego circle per "
                                                      "stage: the nearest ones on the initial guess (pre-filter)")
    search_radius: float = parameter(40.0, unit="m", low=1.0, high=500.0,
                                     description="objects whose predicted centre stays farther from every planned "
                                                 "position than this are left out (pre-filter)")
    behind_distance: float = parameter(2.0, unit="m", low=0.0, high=50.0,
                                       description="objects more than this behind the rear axle now are not ahead")
    longitudinal_margin: float = parameter(1.0, unit="m", low=0.0, high=20.0,
                                           description="added to the radii sum along the ego heading")
    lateral_margin: float = parameter(0.3, unit="m", low=0.0, high=5.0,
                                      description="added to the radii sum across the ego heading")
    time_headway: float = parameter(0.5, unit="s", low=0.0, high=5.0,
                                    description="longitudinal minimum grows by this times the ego speed")
    min_probability: float = parameter(0.1, unit="-", low=0.0, high=1.0,
                                       description="objects and predicted paths less likely than this are ignored")
    soft: bool = parameter(True, unit="-", description="soften the obstacle constraints with an exact-penalty slack")
    slack_l1: float = parameter(1000.0, unit="-", low=0.0, high=1e6, description="L1 weight when soft")
    slack_l2: float = parameter(100.0, unit="-", low=0.0, high=1e6, description="L2 weight when soft")


@dataclass(frozen=True)
class ReplanThresholds:
    """Deviations of the measured state from the previous plan that force a replan from the vehicle."""

    velocity: float = parameter(2.0, unit="m/s", low=0.0, high=20.0, description="speed deviation")
    longitudinal: float = parameter(0.5, unit="m", low=0.0, high=10.0,
                                    description="longitudinal deviation (the vehicle behind or ahead of the plan)")
    lateral: float = parameter(0.25, unit="m", low=0.0, high=5.0, description="lateral deviation")
    heading: float = parameter(0.15, unit="rad", low=0.0, high=3.2, description="heading deviation")
    steering: float = parameter(0.1, unit="rad", low=0.0, high=1.0, description="steering-angle deviation")
    standstill_speed: float = parameter(0.1, unit="m/s", low=0.0, high=2.0,
                                        description="below this (measured and planned) the vehicle stands still")


@dataclass(frozen=True)
class SolverParams:
    """The NLP solver and its budgets."""

    kind: SolverKind = parameter(SolverKind.fatrop, unit="-",
                                 description="fatrop or ipopt, for warm starts from the previous solution")
    cold_kind: SolverKind = parameter(SolverKind.ipopt, unit="-",
                                      description="fatrop or ipopt, for cold starts from the reference and the "
                                                  "retry after a failed warm start")
    jit: bool = parameter(False, unit="-", description="compile the problem's functions to C (cached by hash)")
    jit_cache_dir: str = parameter("", unit="-", description="JIT library cache; '' = $XDG_CACHE_HOME/hplan/supervision")
    max_iterations: int = parameter(100, unit="iterations", low=1, high=10000, description="per solve")
    # fatrop has no per-iteration hook for the deadline (Ipopt has one): its iteration cap is what bounds
    # its solve in wall time. About 1.5-3 ms an iteration on the bench here, so 20 fit the 70 ms budget;
    # a warm start needs 5-7 (hplan bench supervision), one that needs more goes to the Ipopt retry.
    fatrop_max_iterations: int = parameter(20, unit="iterations", low=1, high=10000,
                                           description="per fatrop solve (at most max_iterations)")
    time_budget: float = parameter(0.07, unit="s", low=0.001, high=10.0,
                                   description="real-time budget per solve; beyond it the solve fails")
    cycle_reserve: float = parameter(0.005, unit="s", low=0.0, high=1.0,
                                     description="wall time kept after the last solve for the independent check "
                                                 "and the output: the solves' deadline is time_budget minus this")
    # Far above any solve within max_iterations (100 Ipopt iterations take well under 1 s here): a cap that
    # binds under load would make a lock-step run's result depend on the machine (measured with 0.5 s: the
    # first cold solve of a loaded run hit it, and two runs of the same scenario drove differently).
    lockstep_time_cap: float = parameter(10.0, unit="s", low=0.01, high=60.0,
                                         description="in lock-step simulation the solve is capped by iterations; "
                                                     "this wall time only stops a runaway Ipopt solve; budget "
                                                     "misses are only reported")
    tolerance: float = parameter(1e-6, unit="-", low=1e-12, high=1e-2, description="NLP convergence tolerance")
    mu_init: float = parameter(1e-4, unit="-", low=1e-12, high=10.0,
                               description="initial barrier parameter, warm start (from the previous solution)")
    bound_push: float = parameter(1e-6, unit="-", low=1e-12, high=1.0,
                                  description="initial push into the bounds, warm start")
    cold_mu_init: float = parameter(1e-2, unit="-", low=1e-12, high=10.0,
                                    description="initial barrier parameter, cold start (from the reference)")
    cold_bound_push: float = parameter(1e-2, unit="-", low=1e-12, high=1.0,
                                       description="initial push into the bounds, cold start")
    slack_tolerance: float = parameter(1e-4, unit="m", low=0.0, high=1.0,
                                       description="a solution whose slack exceeds this is not a success")
    check_tolerance: float = parameter(1e-4, unit="-", low=0.0, high=1.0,
                                       description="independent re-check: any group violated beyond this fails")


@dataclass(frozen=True)
class SupervisionParams:
    """Everything the supervision core needs besides the vehicle and the map."""

    horizon: float = parameter(5.0, unit="s", low=0.5, high=15.0, description="output horizon")
    steps: int = parameter(50, unit="steps", low=5, high=200, description="shooting intervals (dt = horizon / steps)")
    reference_timeout: float = parameter(0.5, unit="s", low=0.01, high=10.0,
                                         description="a reference older than this is stale")
    ego_timeout: float = parameter(0.2, unit="s", low=0.01, high=5.0, description="an ego state older than this is stale")
    objects_timeout: float = parameter(1.0, unit="s", low=0.01, high=10.0, description="objects older than this are stale")
    future_tolerance: float = future_tolerance_parameter()
    # The corridor's lane-change rule (planning_common.maps.route_tracker): must equal the fallback's, whose
    # lane changes this corridor bounds (a test checks the shipped files).
    lane_change_time: float = parameter(LANE_CHANGE_TIME, unit="s", low=1.0, high=15.0,
                                        description="lane-change blend length per m/s of the route's top speed limit")
    standstill_reference_speed: float = parameter(0.05, unit="m/s", low=0.0, high=1.0,
                                                  description="a reference never faster than this is a standstill")
    weights: CostWeights = field(default_factory=CostWeights)
    scales: ResidualScales = field(default_factory=ResidualScales)
    corridor: CorridorParams = field(default_factory=CorridorParams)
    obstacles: ObstacleParams = field(default_factory=ObstacleParams)
    replan: ReplanThresholds = field(default_factory=ReplanThresholds)
    solver: SolverParams = field(default_factory=SolverParams)

    @property
    def dt(self) -> float:
        return self.horizon / self.steps


@dataclass(frozen=True)
class SupervisionParamsFile:
    trajectory_supervision: SupervisionParams


def default_params_file() -> Path:
    """The ``params.yaml`` shipped with the package."""
    return Path(__file__).resolve().parent / "config" / "params.yaml"


def load_supervision_params(path: str | Path | None = None) -> SupervisionParams:
    """Load and validate the supervision parameters (default: the shipped file)."""
    return load_parameters(SupervisionParamsFile, path or default_params_file()).trajectory_supervision
