"""The supervision OCP: built once with CasADi, solved every cycle with new parameters.

Model (rear-axle reference point, kinematic single track, wheelbase ``L``)
    state ``x = [x, y, s, v, a, psi, delta]``, controls ``u = [j, alpha]``;
    ``x' = v cos psi, y' = v sin psi, s' = v, v' = a, a' = j, psi' = v tan(delta) / L,
    delta' = alpha``, integrated with one RK4 step per shooting interval.

Decision variables, in the stage order fatrop's structure detection needs
    ``x_0, u_0, x_1, u_1, ..., x_N, u_N, x_{N+1}``. Every stage ``k = 0..N`` owns
    the controls that act on its interval plus its slacks (corridor, optionally
    obstacles). The output is ``x_0..x_N`` with ``u_0..u_N`` (the full state and
    controls at every one of the ``N + 1`` points); ``x_{N+1}`` only closes the last
    interval so that the last output point has controls and a slack like the others.

Cost: the stage cost of the paper with its normalised residuals and weights, with one
deliberate difference: the acceleration residuals (a+, a-, a_n) are taken relative to the
matched reference's own acceleration and lateral acceleration. With the absolute residuals and
the authors' weights, a feasible reference that accelerates or curves is not reproduced (its
acceleration costs more than the resulting speed and lateral lag: measured 1.5-3 m/s and 0.2 m
on the test track); relative to the reference, a feasible reference costs nothing but its jerk,
while jerk, lateral jerk and steering rate stay absolute and smooth what is not drivable.

Constraints, per stage ``k``: first the dynamics gap ``x_{k+1} - F(x_k, u_k) = 0``,
then (``k >= 1``; ``x_0`` is fixed by equal bounds) the stage's path constraints:
``|a_n| <= a_n,max`` and ``a^2 + a_n^2 <= 9.81^2`` (with ``a_n = v^2 tan(delta) / L``),
two corridor rows per ego circle (soft), and one ellipse row per ego-circle/object-circle
pair and object slot (optionally soft). Bounds come from the vehicle file's ``ocp``
limits; the steering bound also honours the curvature limit (``tan(delta) / L``).

Parameters, per stage ``k = 0..N`` (see :class:`ParameterLayout`): the spatially matched
reference point (x, y, heading, velocity, acceleration, lateral acceleration), per ego circle the matched corridor point
(x, y, heading, curvature, left and right bound) and its object-circle slots (x, y, radius:
the nearest object circles to that ego circle on the initial guess, unused slots parked far
away). Nothing in the problem is rebuilt per cycle.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from planning_common.geometry import covering_circles_local
from planning_common.vehicle import VehicleParams
from trajectory_supervision_node.params import SolverKind, SupervisionParams

#: State components, in order.
STATE_NAMES = ("x", "y", "s", "v", "a", "psi", "delta")
IX, IY, IS, IV, IA, IPSI, IDELTA = range(7)
NX = len(STATE_NAMES)
#: Physical controls, in order (slacks follow them in each stage's control vector).
CONTROL_NAMES = ("jerk", "steering_rate")
IJ, IALPHA = range(2)

GRAVITY = 9.81  # m/s^2, friction-circle radius a^2 + a_n^2 <= g^2

#: A parked object slot sits this far (m) from the initial position in x and y.
PARK_DISTANCE = 1.0e3
#: Steering guard (rad): tan() is evaluated on delta clamped to this, far from its pole.
_TAN_GUARD = 1.4


@dataclass(frozen=True)
class EgoCircles:
    """The ego's covering circles: centres ``offsets`` (m ahead of the rear axle), one radius (m)."""

    offsets: tuple[float, ...]
    radius: float

    @classmethod
    def of(cls, vehicle: VehicleParams) -> "EgoCircles":
        dims = vehicle.dimensions
        centres, radius = covering_circles_local(dims.length, dims.width)
        return cls(tuple(float(c) + dims.center_offset for c in centres[:, 0]), float(radius))


@dataclass(frozen=True)
class ParameterLayout:
    """Where each parameter sits in the per-stage block of the parameter vector."""

    ego_circles: int
    pairs_per_circle: int  # object-circle slots per ego circle

    REFERENCE = 6  # x, y, heading, velocity, acceleration, lateral acceleration
    CORRIDOR = 6  # x, y, heading, curvature, left, right -- per ego circle

    SLOT = 3  # object circle x, y, radius -- per pair slot

    @property
    def corridor_start(self) -> int:
        return self.REFERENCE

    @property
    def objects_start(self) -> int:
        return self.REFERENCE + self.CORRIDOR * self.ego_circles

    @property
    def stage_size(self) -> int:
        return self.objects_start + self.SLOT * self.pairs_per_circle * self.ego_circles

    def slot(self, circle: int, pair: int) -> int:
        """Offset in the stage block of the object-circle slot ``pair`` of ego circle ``circle``."""
        return self.objects_start + self.SLOT * (circle * self.pairs_per_circle + pair)


def steering_bound(vehicle: VehicleParams) -> float:
    """|delta| bound (rad): the steering limit, or the curvature limit's steering if tighter."""
    limits = vehicle.limits.ocp
    kappa = min(abs(limits.curvature[0]), abs(limits.curvature[1]))
    return min(abs(limits.steering_angle[0]), abs(limits.steering_angle[1]),
               math.atan(kappa * vehicle.dimensions.wheelbase))


@dataclass
class Solution:
    """One solve's raw result (``N + 1`` output points)."""

    states: np.ndarray  # (N+1, 7)
    controls: np.ndarray  # (N+1, 2)
    corridor_slack: np.ndarray  # (N+1,) m
    obstacle_slack: np.ndarray  # (N+1,) -, zeros when the obstacles are hard
    w: np.ndarray  # the whole primal vector, for the next warm start
    lam_w: np.ndarray
    lam_g: np.ndarray
    solver_status: str
    iterations: int
    converged: bool
    solve_time: float  # s, wall clock inside the solver call
    # s, the longest single iteration: measured between Ipopt's iteration callbacks; fatrop reports no
    # iterations to a callback, so for it the solve's mean iteration (solve_time / iterations).
    longest_iteration: float = 0.0


#: No number the problem is built from may exceed this (m, m/s, rad, ...): far beyond any drive, far inside
#: what the solvers' arithmetic survives.
SOLVER_INPUT_BOUND = 1e7


class UnsolvableInput(ValueError):
    """The solver was handed a non-finite or absurd number; nothing was solved."""


class IterationDeadline(ca.Callback):
    """Ipopt's iteration callback: stops the solve at the first iteration past ``deadline``
    (``time.perf_counter()`` s; None = never) and measures the longest iteration.

    This is how the supervision keeps a cycle inside its wall-time budget outside lock-step: a
    solve ends within one iteration of the deadline ("User_Requested_Stop"), whatever remains of
    the budget when it starts. Ipopt's own ``max_wall_time`` is fixed when the solver is built.
    """

    def __init__(self, n_w: int, n_g: int, n_p: int) -> None:
        ca.Callback.__init__(self)
        self._sizes = {"x": n_w, "lam_x": n_w, "g": n_g, "lam_g": n_g, "lam_p": n_p, "f": 1}
        self.deadline: float | None = None
        self.longest_iteration = 0.0
        self._last = 0.0
        self.construct("iteration_deadline", {})

    def start(self, deadline: float | None) -> None:
        self.deadline, self.longest_iteration, self._last = deadline, 0.0, time.perf_counter()

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "stop"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = self._sizes.get(ca.nlpsol_out(i), 0)
        return ca.Sparsity.dense(n) if n else ca.Sparsity(0, 0)

    def eval(self, arg) -> list[int]:
        now = time.perf_counter()
        self.longest_iteration = max(self.longest_iteration, now - self._last)
        self._last = now
        return [1 if self.deadline is not None and now >= self.deadline else 0]


class SupervisionOCP:
    """The NLP, built once for one parameter set and vehicle; :meth:`solve` per cycle."""

    def __init__(self, params: SupervisionParams, vehicle: VehicleParams) -> None:
        self.params = params
        self.vehicle = vehicle
        self.steps = params.steps
        self.dt = params.dt
        self.ego = EgoCircles.of(vehicle)
        obstacles = params.obstacles
        self.soft_obstacles = obstacles.soft and obstacles.max_objects > 0
        pairs = obstacles.pairs_per_ego_circle if obstacles.max_objects > 0 else 0
        self.layout = ParameterLayout(len(self.ego.offsets), pairs)
        self.nu = 2 + 1 + (1 if self.soft_obstacles else 0)  # j, alpha, corridor slack[, obstacle slack]
        self.delta_max = steering_bound(vehicle)
        self._build()
        # Two solver instances: a warm start sits next to the optimum and wants a small initial
        # barrier (fatrop is fastest there); a cold start from the reference needs robust settings
        # (Ipopt's filter line search recovers from poor guesses where fatrop gives up).
        sp = params.solver
        self._kinds = {False: sp.kind, True: sp.cold_kind}
        self._deadlines: dict[bool, IterationDeadline] = {}  # per Ipopt instance (cold?), kept alive here
        self.jit_builds = self._prepare_jit() if sp.jit else ()
        self._solvers = {False: self._make_solver(sp.kind, sp.mu_init, sp.bound_push, cold=False),
                         True: self._make_solver(sp.cold_kind, sp.cold_mu_init, sp.cold_bound_push, cold=True)}

    # ------------------------------------------------------------------ model

    def _rhs(self, x: ca.SX, u: ca.SX) -> ca.SX:
        wheelbase = self.vehicle.dimensions.wheelbase
        v, a, psi, delta = x[IV], x[IA], x[IPSI], x[IDELTA]
        tan_delta = ca.tan(ca.fmax(ca.fmin(delta, _TAN_GUARD), -_TAN_GUARD))
        return ca.vertcat(v * ca.cos(psi), v * ca.sin(psi), v, a, u[IJ], v * tan_delta / wheelbase, u[IALPHA])

    def _rk4(self, x: ca.SX, u: ca.SX) -> ca.SX:
        h = self.dt
        k1 = self._rhs(x, u)
        k2 = self._rhs(x + h / 2 * k1, u)
        k3 = self._rhs(x + h / 2 * k2, u)
        k4 = self._rhs(x + h * k3, u)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def _lateral_terms(self, x: ca.SX, u: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Lateral acceleration a_n = v psi' and lateral jerk j_n = a psi' + v psi''."""
        wheelbase = self.vehicle.dimensions.wheelbase
        v, a, delta = x[IV], x[IA], x[IDELTA]
        tan_delta = ca.tan(ca.fmax(ca.fmin(delta, _TAN_GUARD), -_TAN_GUARD))
        yaw_rate = v * tan_delta / wheelbase
        yaw_acceleration = (a * tan_delta + v * u[IALPHA] * (1.0 + tan_delta ** 2)) / wheelbase
        return v * yaw_rate, a * yaw_rate + v * yaw_acceleration

    # ------------------------------------------------------------------ problem

    def _build(self) -> None:
        p, layout, n = self.params, self.layout, self.steps
        w_, sc = p.weights, p.scales
        limits = self.vehicle.limits.ocp
        self.P = ca.SX.sym("p", layout.stage_size * (n + 1))
        X = [ca.SX.sym(f"x{k}", NX) for k in range(n + 2)]
        U = [ca.SX.sym(f"u{k}", self.nu) for k in range(n + 1)]
        w, lbw, ubw = [], [], []
        g, lbg, ubg, equality = [], [], [], []
        cost = 0
        inf = ca.inf
        x_lb = [-inf, -inf, -inf, limits.velocity[0], limits.acceleration[0], -inf, -self.delta_max]
        x_ub = [inf, inf, inf, limits.velocity[1], limits.acceleration[1], inf, self.delta_max]
        u_lb = [limits.jerk[0], limits.steering_rate[0]] + [0.0] * (self.nu - 2)
        u_ub = [limits.jerk[1], limits.steering_rate[1]] + [inf] * (self.nu - 2)
        a_n_max = min(abs(limits.lateral_acceleration[0]), abs(limits.lateral_acceleration[1]))
        ego_r = self.ego.radius
        obstacle_rows = 0

        def rows(expressions, low, high):
            for e in expressions:
                g.append(e)
                lbg.append(low)
                ubg.append(high)
                equality.append(False)

        for k in range(n + 1):
            x, u = X[k], U[k]
            pk = self.P[k * layout.stage_size:(k + 1) * layout.stage_size]
            w += [x, u]
            lbw += x_lb + u_lb
            ubw += x_ub + u_ub
            # Dynamics first (fatrop's stage structure), then this stage's path constraints.
            g.append(X[k + 1] - self._rk4(x, u))
            lbg += [0.0] * NX
            ubg += [0.0] * NX
            equality += [True] * NX

            a_n, j_n = self._lateral_terms(x, u)
            xr, yr, hr, vr, ar, a_n_ref = (pk[m] for m in range(6))
            e_lat = (-(x[IX] - xr) * ca.sin(hr) + (x[IY] - yr) * ca.cos(hr)) / sc.lateral
            v_scale = ca.fmax(vr, sc.min_velocity)
            tracking = (w_.lateral * e_lat ** 2
                        + w_.overspeed * (ca.fmax(x[IV] - vr, 0) / v_scale) ** 2
                        + w_.underspeed * (ca.fmax(vr - x[IV], 0) / v_scale) ** 2
                        + w_.acceleration_positive * (ca.fmax(x[IA] - ar, 0) / sc.acceleration) ** 2
                        + w_.acceleration_negative * (ca.fmin(x[IA] - ar, 0) / sc.acceleration) ** 2
                        + w_.lateral_acceleration * ((a_n - a_n_ref) / sc.acceleration) ** 2)
            effort = (w_.jerk_positive * (ca.fmax(u[IJ], 0) / sc.jerk) ** 2
                      + w_.jerk_negative * (ca.fmin(u[IJ], 0) / sc.jerk) ** 2
                      + w_.lateral_jerk * (j_n / sc.jerk) ** 2
                      + w_.steering_rate * (u[IALPHA] / sc.steering_rate) ** 2)
            sigma = u[2]
            slack_cost = p.corridor.slack_l1 * sigma + p.corridor.slack_l2 * sigma ** 2
            if self.soft_obstacles:
                sigma_obs = u[3]
                slack_cost += p.obstacles.slack_l1 * sigma_obs + p.obstacles.slack_l2 * sigma_obs ** 2
            cost += w_.horizon_factor ** k * tracking + effort + slack_cost
            if k == 0:
                continue  # x_0 is fixed; its slacks are pinned to zero by the cost

            rows([a_n], -a_n_max, a_n_max)
            rows([x[IA] ** 2 + a_n ** 2], -inf, GRAVITY ** 2)
            cos_psi, sin_psi = ca.cos(x[IPSI]), ca.sin(x[IPSI])
            centres = [(x[IX] + o * cos_psi, x[IY] + o * sin_psi) for o in self.ego.offsets]
            for i, (cx, cy) in enumerate(centres):
                c = pk[layout.corridor_start + i * layout.CORRIDOR:][:layout.CORRIDOR]
                px, py, hc, kappa, left, right = (c[m] for m in range(6))
                xi = (cx - px) * ca.cos(hc) + (cy - py) * ca.sin(hc)
                eta = -(cx - px) * ca.sin(hc) + (cy - py) * ca.cos(hc)
                lateral = eta - 0.5 * kappa * xi ** 2  # offset from the curved corridor line, 2nd order
                clearance = ego_r + p.corridor.margin + p.corridor.ocp_allowance
                rows([left - lateral - clearance + sigma, lateral - right - clearance + sigma], 0.0, inf)
            obs = p.obstacles
            for i, (cx, cy) in enumerate(centres):
                for q in range(layout.pairs_per_circle):
                    ox, oy, radius = (pk[layout.slot(i, q) + m] for m in range(3))
                    lon_min = ego_r + radius + obs.longitudinal_margin + obs.time_headway * x[IV]
                    lat_min = ego_r + radius + obs.lateral_margin
                    d_lon = (ox - cx) * cos_psi + (oy - cy) * sin_psi
                    d_lat = -(ox - cx) * sin_psi + (oy - cy) * cos_psi
                    h = (d_lon / lon_min) ** 2 + (d_lat / lat_min) ** 2 - 1.0
                    rows([h + u[3] if self.soft_obstacles else h], 0.0, inf)
                    obstacle_rows += 1
        w.append(X[n + 1])
        lbw += [-inf] * NX
        ubw += [inf] * NX
        psi_ref_n = self.P[n * layout.stage_size + 2]
        cost += w_.terminal_heading * ((X[n][IPSI] - psi_ref_n) / sc.heading) ** 2

        self.nlp = {"x": ca.vertcat(*w), "p": self.P, "f": cost, "g": ca.vertcat(*g)}
        self.lbw, self.ubw = np.array(lbw, dtype=float), np.array(ubw, dtype=float)
        self.lbg, self.ubg = np.array(lbg, dtype=float), np.array(ubg, dtype=float)
        self.equality = equality
        self.stage_width = NX + self.nu
        self.n_w = self.lbw.size
        self.n_g = self.lbg.size
        self.obstacle_rows = obstacle_rows

    def _make_solver(self, kind: SolverKind, mu_init: float, bound_push: float, cold: bool) -> ca.Function:
        plugin, opts = self._solver_options(kind, mu_init, bound_push)
        runtime = {}
        if kind is SolverKind.ipopt:  # fatrop ignores iteration callbacks
            self._deadlines[cold] = IterationDeadline(self.n_w, self.n_g, self.P.numel())
            runtime["iteration_callback"] = self._deadlines[cold]
        if not self.params.solver.jit:
            return ca.nlpsol("supervision", plugin, self.nlp, dict(opts, **runtime))
        from trajectory_supervision_node.jit import cache_dir, compiled_nlpsol

        solver, _ = compiled_nlpsol("supervision", plugin, self.nlp, opts, cache_dir(self.params.solver.jit_cache_dir),
                                    runtime_opts=runtime)
        return solver

    def _prepare_jit(self):
        """Compiled functions (trajectory_supervision_node.jit), cached by a hash of the problem: the
        libraries of both solver instances, the missing ones compiled in parallel."""
        from trajectory_supervision_node.jit import cache_dir, prepare_libraries

        sp = self.params.solver
        return prepare_libraries(self.nlp, [self._solver_options(sp.kind, sp.mu_init, sp.bound_push),
                                            self._solver_options(sp.cold_kind, sp.cold_mu_init, sp.cold_bound_push)],
                                 cache_dir(sp.jit_cache_dir))

    def _solver_options(self, kind: SolverKind, mu_init: float, bound_push: float) -> tuple[str, dict]:
        """The nlpsol plugin and options of one solver instance."""
        sp = self.params.solver
        common = {"expand": True, "print_time": False, "error_on_fail": False}
        if kind is SolverKind.fatrop:
            return "fatrop", dict(common, structure_detection="auto", equality=self.equality, debug=False,
                                  fatrop={"print_level": 0, "max_iter": min(sp.max_iterations, sp.fatrop_max_iterations),
                                          "tol": sp.tolerance,
                                          "mu_init": mu_init, "bound_push": bound_push})
        return "ipopt", dict(common, ipopt={"print_level": 0, "sb": "yes", "max_iter": sp.max_iterations,
                                            "tol": sp.tolerance, "mu_strategy": "adaptive", "mu_init": mu_init,
                                            "bound_push": bound_push, "bound_frac": bound_push,
                                            "warm_start_init_point": "yes",
                                            "max_wall_time": sp.lockstep_time_cap})

    # ------------------------------------------------------------------ layout helpers

    def pack(self, states: np.ndarray, controls: np.ndarray, terminal: np.ndarray | None = None) -> np.ndarray:
        """A primal vector from ``N + 1`` states and controls (slacks 0); ``terminal`` is x_{N+1}."""
        n = self.steps
        w = np.zeros(self.n_w)
        blocks = w[:(n + 1) * self.stage_width].reshape(n + 1, self.stage_width)
        blocks[:, :NX] = states
        blocks[:, NX:NX + 2] = controls
        w[(n + 1) * self.stage_width:] = states[-1] if terminal is None else terminal
        return w

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """States (N+1, 7), controls (N+1, 2), corridor and obstacle slack (N+1,), and x_{N+1}."""
        n = self.steps
        blocks = np.asarray(w[:(n + 1) * self.stage_width]).reshape(n + 1, self.stage_width)
        obstacle = blocks[:, NX + 3] if self.soft_obstacles else np.zeros(n + 1)
        return (blocks[:, :NX].copy(), blocks[:, NX:NX + 2].copy(), blocks[:, NX + 2].copy(), obstacle.copy(),
                np.asarray(w[(n + 1) * self.stage_width:]).copy())

    # ------------------------------------------------------------------ solve

    def solve(self, x0: np.ndarray, parameters: np.ndarray, w_guess: np.ndarray,
              lam_w: np.ndarray | None = None, lam_g: np.ndarray | None = None, *, cold: bool = False,
              s_max: float = math.inf, deadline: float | None = None) -> Solution:
        """Solve from the fixed initial state ``x0`` (7,) with a primal (and, for Ipopt, dual) guess;
        ``cold`` picks the solver settings for a guess that is not a previous solution; ``s_max``
        (m) bounds the distance driven at every later node (the reference's standstill point);
        ``deadline`` (``time.perf_counter()`` s) stops an Ipopt solve at its first iteration past it
        (fatrop has no per-iteration hook: its ``max_iterations`` bounds it)."""
        for name, values in (("initial state", x0), ("parameters", parameters), ("initial guess", w_guess)):
            # Last line of defence: a non-finite or absurd number reaching the solver can make it loop for
            # ever (fatrop did, on a NaN gradient), and nothing can interrupt it from here.
            if not np.all(np.abs(values) <= SOLVER_INPUT_BOUND):
                raise UnsolvableInput(f"{name} not finite or beyond {SOLVER_INPUT_BOUND:g}: refused before the solve")
        lbw, ubw = self.lbw.copy(), self.ubw.copy()
        ubw[IS::self.stage_width][:self.steps + 1] = s_max  # a bound per solve: nothing is rebuilt
        ubw[(self.steps + 1) * self.stage_width + IS] = s_max
        lbw[:NX] = ubw[:NX] = x0
        guess = np.clip(w_guess, lbw, ubw)
        args = {"x0": guess, "p": parameters, "lbx": lbw, "ubx": ubw, "lbg": self.lbg, "ubg": self.ubg}
        if self._kinds[cold] is SolverKind.ipopt and lam_w is not None and lam_g is not None:
            args["lam_x0"], args["lam_g0"] = lam_w, lam_g
        deadline_check = self._deadlines.get(cold)
        if deadline_check is not None:
            deadline_check.start(deadline)
        started = time.perf_counter()
        solver = self._solvers[cold]
        result = solver(**args)
        solve_time = time.perf_counter() - started
        stats = solver.stats()
        iterations = int(stats.get("iter_count", -1))
        longest = (deadline_check.longest_iteration if deadline_check is not None
                   else solve_time / max(iterations, 1))
        w = np.asarray(result["x"]).ravel()
        states, controls, corridor_slack, obstacle_slack, _ = self.unpack(w)
        return Solution(states=states, controls=controls, corridor_slack=corridor_slack,
                        obstacle_slack=obstacle_slack, w=w, lam_w=np.asarray(result["lam_x"]).ravel(),
                        lam_g=np.asarray(result["lam_g"]).ravel(),
                        solver_status=_status_text(self._kinds[cold], stats),
                        iterations=iterations, converged=bool(stats.get("success", False)),
                        solve_time=solve_time, longest_iteration=longest)


def _status_text(kind: SolverKind, stats: dict) -> str:
    """The solver's own return status; fatrop's numeric flag gets CasADi's unified status beside it."""
    status = stats.get("return_status", "unknown")
    if isinstance(status, str):
        return status
    return f"{kind.value} return status {status} ({stats.get('unified_return_status', 'unknown')})"
