"""Per-channel limit-parameter estimator: linear model + linear compensator + online network.

For one EPS channel (speed, depth or pitch) the closed-loop dynamics of the limit parameter y
under its order u are approximated by

    relative degree 1:  ẏ = a₀y + b₀u + c₀ + Δ
    relative degree 2:  ÿ = a₁ẏ + a₀y + b₀u + c₀ + Δ

with a₀, a₁, b₀, c₀ scheduled on speed (a :class:`SpeedSchedule` identified from the plant's
linearisation at a few speeds) and Δ the modelling error. The estimator runs the model with a
linear compensator that keeps it on the measurement,

    rd 1:  dŷ/dt = a₀ŷ + b₀u + c₀ + Δ̂ + k_y(y − ŷ)
    rd 2:  dŷ/dt = v̂ + k_y(y − ŷ),   dv̂/dt = a₁v̂ + a₀ŷ + b₀u + c₀ + Δ̂ + k_v(ẏ − v̂)

and a network Δ̂(y, ẏ, u, U) (inputs in that order) that learns Δ online from the estimation
error ξ = ŷ − y (rd 1) or ξ = (v̂ − ẏ) + λ(ŷ − y) (rd 2; the filter from Δ̂ − Δ to ξ,
(s + k_y + λ)/(s² + (k_y + k_v − a₁)s + k_y(k_v − a₁) − a₀), is strictly positive real for
0 ≤ λ < k_v − a₁ with k_y + λ > 0). States are integrated with the tick's dt semi-implicitly
(the compensator and damping terms implicit), so the gains do not limit the tick rate.

Outputs for the EPS: the dynamic-trim prediction y_DT = −(b₀u + c₀ + Δ̂)/a₀ (the value y settles
to under the present order, Δ̂ held; for the second-order closed-loop approximation
a₀ = −ω², b₀ = ω² this is y_DT = u + Δ̂/ω²), and the limit commands for an upper and a lower
limit of y, each from its own :class:`DynamicTrimSolver` warm-started at its last solution
(for a Δ̂ that does not depend on u, u_lim = y_max − Δ̂/ω²).

No allocation per tick; a non-finite measurement skips the compensator and the learning for
that tick and counts a fault.
"""

from __future__ import annotations

import math

import numpy as np

from subeps.firmware_py.fixed_point import DynamicTrimSolver
from subeps.firmware_py.nn import OnlineNetwork
from subeps.firmware_py.schedule import SpeedSchedule

NETWORK_INPUTS = ("y", "y_rate", "command", "speed")


class LimitParameterEstimator:
    """Estimator of one limit parameter (see the module docstring for the equations).

    ``schedule`` must have columns a0, b0, c0 (and a1 for relative degree 2). ``gain_y`` and
    ``gain_rate`` are k_y and k_v [1/s]; ``rate_weight`` is λ. ``network`` (4 inputs, 1 output)
    may be None for a purely linear estimator. ``delta_limit`` bounds |Δ̂| as used in the model.
    ``u_min``/``u_max`` is the range of the order, which the limit commands stay in;
    ``tolerance`` and ``max_iterations`` configure the two dynamic-trim solvers ``upper`` and
    ``lower`` (their attributes give each solve's status). ``columns`` prefixes the column names
    (a schedule shared by several estimators, e.g. ``"depth_a0"``; it interpolates once per x).
    """

    def __init__(self, schedule: SpeedSchedule, *, relative_degree: int, gain_y: float,
                 u_min: float, u_max: float, gain_rate: float = 0.0, rate_weight: float = 0.0,
                 network: OnlineNetwork | None = None, learn: bool = True,
                 delta_limit: float = math.inf, tolerance: float = 1e-6,
                 max_iterations: int = 12, initial: float = 0.0, columns: str = ""):
        if relative_degree not in (1, 2):
            raise ValueError("estimator: relative_degree must be 1 or 2")
        needed = tuple(columns + n for n in ("a0", "b0", "c0")
                       + (("a1",) if relative_degree == 2 else ()))
        missing = [n for n in needed if n not in schedule.names]
        if missing:
            raise ValueError(f"estimator: schedule lacks column(s) {missing}")
        if gain_y < 0.0 or gain_rate < 0.0 or rate_weight < 0.0:
            raise ValueError("estimator: gains and rate_weight must be ≥ 0")
        if network is not None and (network.n_inputs != len(NETWORK_INPUTS)
                                    or network.n_outputs != 1):
            raise ValueError(f"estimator: the network needs inputs {NETWORK_INPUTS} and one "
                             "output")
        self.schedule = schedule
        self.upper = DynamicTrimSolver(u_min=u_min, u_max=u_max, tolerance=tolerance,
                                       max_iterations=max_iterations)
        self.lower = DynamicTrimSolver(u_min=u_min, u_max=u_max, tolerance=tolerance,
                                       max_iterations=max_iterations)
        self.relative_degree = relative_degree
        self.gain_y = float(gain_y)
        self.gain_rate = float(gain_rate)
        self.rate_weight = float(rate_weight)
        self.network = network
        self.learn = learn
        self.delta_limit = float(delta_limit)
        self._i_a0 = schedule.index(columns + "a0")
        self._i_b0 = schedule.index(columns + "b0")
        self._i_c0 = schedule.index(columns + "c0")
        self._i_a1 = schedule.index(columns + "a1") if relative_degree == 2 else -1
        self.a0 = self.a1 = self.b0 = self.c0 = 0.0
        self.y_hat = float(initial)
        self.rate_hat = 0.0
        self.delta = 0.0
        self.xi = 0.0
        self.command = 0.0
        self.speed = 0.0
        self.faults = 0
        self._x = np.zeros(len(NETWORK_INPUTS))
        self._x_trim = np.zeros(len(NETWORK_INPUTS))
        self._delta_at_trim_fn = self._delta_at_trim  # bound once: no allocation per solve
        # a network with a compiled dynamic-trim solve (eps.ModelErrorNetwork) is solved in one
        # compiled call per solve, bit-identical to DynamicTrimSolver.solve with _delta_at_trim
        self._compiled = network is not None and hasattr(network, "solve_trim")
        if self._compiled:
            self._upper_buf = network.solver_buffers(self.upper, self.delta_limit)
            self._lower_buf = network.solver_buffers(self.lower, self.delta_limit)
        self._coefficients(0.0)

    def reset(self, y: float, rate: float = 0.0) -> None:
        """Put the estimate on the measurement (start-up, or after a long sensor outage)."""
        self.y_hat = y
        self.rate_hat = rate
        self.xi = 0.0

    def _coefficients(self, speed: float) -> None:
        s = self.schedule
        s.at(speed)
        v = s.values
        self.a0 = v[self._i_a0]
        self.b0 = v[self._i_b0]
        self.c0 = v[self._i_c0]
        self.a1 = v[self._i_a1] if self._i_a1 >= 0 else 0.0

    def _clip_delta(self, d: float) -> float:
        lim = self.delta_limit
        if not math.isfinite(d):
            return 0.0
        return d if -lim <= d <= lim else (lim if d > 0.0 else -lim)

    def update(self, y: float, y_rate: float, u: float, speed: float, dt: float) -> float:
        """Take the tick's measurement y (and ẏ), order u and speed; advance by dt.

        Returns ŷ, the estimate predicted for the next tick.
        """
        if not (dt > 0.0 and math.isfinite(dt)):
            self.faults += 1
            return self.y_hat
        if math.isfinite(speed):
            self.speed = speed
        speed = self.speed
        # _coefficients(speed), inlined (the schedule is shared: interpolated once per speed)
        sch = self.schedule
        sch.at(speed)
        v = sch.values
        a0 = self.a0 = v[self._i_a0]
        b0 = self.b0 = v[self._i_b0]
        c0 = self.c0 = v[self._i_c0]
        a1 = self.a1 = v[self._i_a1] if self._i_a1 >= 0 else 0.0
        if math.isfinite(u):
            self.command = u
        else:
            u = self.command
        rd2 = self.relative_degree == 2
        y_hat = self.y_hat
        measured = math.isfinite(y) and (math.isfinite(y_rate) or not rd2)
        if measured:
            e = y_hat - y
            xi = self.xi = (self.rate_hat - y_rate) + self.rate_weight * e if rd2 else e
            ky = self.gain_y
            kv = self.gain_rate
        else:
            self.faults += 1
            xi = self.xi
            y = y_hat
            y_rate = self.rate_hat
            ky = kv = 0.0
        net = self.network
        if net is not None:
            x = self._x
            x[0] = y
            x[1] = y_rate if math.isfinite(y_rate) else 0.0
            x[2] = u
            x[3] = speed
            if measured and self.learn:
                # learn from ξ at the inputs of the last tick, then evaluate at this tick's
                d = net.step(x, xi, dt)
            else:
                d = net.forward(x)
            lim = self.delta_limit          # _clip_delta, inlined
            if not math.isfinite(d):
                d = 0.0
            elif not -lim <= d <= lim:
                d = lim if d > 0.0 else -lim
            self.delta = d
        force = b0 * u + c0 + self.delta
        if rd2:
            den = 1.0 - dt * (a1 - kv)
            den = den if den > 0.0 else 1.0
            accel = a0 * y_hat + force + kv * y_rate
            rate_hat = (self.rate_hat + dt * accel) / den
            self.rate_hat = rate_hat
            y_hat = (y_hat + dt * (rate_hat + ky * y)) / (1.0 + dt * ky)
            self.y_hat = y_hat
        else:
            den = 1.0 - dt * (a0 - ky)
            den = den if den > 0.0 else 1.0
            y_hat = (y_hat + dt * (force + ky * y)) / den
            self.y_hat = y_hat
            self.rate_hat = a0 * y_hat + force
        return y_hat

    def dynamic_trim(self) -> float:
        """y_DT: where y settles under the present order with Δ̂ held (NaN if a₀ = 0)."""
        if self.a0 == 0.0:
            return math.nan
        return -(self.b0 * self.command + self.c0 + self.delta) / self.a0

    def _delta_at_trim(self, y: float, speed: float, u: float) -> float:
        """Δ̂ at dynamic trim: y at its limit, ẏ = 0, order u, present speed."""
        net = self.network
        if net is None:
            return 0.0
        x = self._x_trim
        x[0] = y
        x[1] = 0.0
        x[2] = u
        x[3] = speed
        return self._clip_delta(net.predict(x))

    def _solve(self, solver: DynamicTrimSolver, y_limit: float, u_safe: float,
               buffers=None) -> float:
        start = solver.u_lim if solver.converged else self.command
        if buffers is not None:
            return self.network.solve_trim(solver, buffers[0], buffers[1], y_limit, self.a0,
                                           self.b0, self.c0, self.speed, start, u_safe)
        return solver.solve(y_limit, self.a0, self.b0, self.c0, self._delta_at_trim_fn,
                            self.speed, start, u_safe)

    def upper_limit_command(self, y_max: float, u_safe: float) -> float:
        """The order at which y would settle on its upper limit ``y_max``.

        ``u_safe`` is returned if the fixed-point iteration fails (e.g. the most conservative
        order for this limit); ``upper`` holds the solve's status.
        """
        return self._solve(self.upper, y_max, u_safe,
                           self._upper_buf if self._compiled else None)

    def lower_limit_command(self, y_min: float, u_safe: float) -> float:
        """As :meth:`upper_limit_command`, for the lower limit ``y_min`` (status in ``lower``)."""
        return self._solve(self.lower, y_min, u_safe,
                           self._lower_buf if self._compiled else None)
