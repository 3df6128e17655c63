"""Time-history runs of one vehicle: held inputs, timed events, an optional controller."""

from __future__ import annotations

import csv
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from subeps.sim.vehicle import Vehicle


@dataclass(frozen=True)
class Event:
    """At ``t_s``, set the named inputs (faults and orders are inputs: see input_names)."""

    t_s: float
    inputs: dict[str, float]


@dataclass
class Trajectory:
    """Recorded samples: times (s), states and inputs in the vehicle's documented order."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.state_names:
            return self.x[:, self.state_names.index(name)]
        if name in self.input_names:
            return self.u[:, self.input_names.index(name)]
        raise KeyError(f"no state or input named {name!r}")

    def to_csv(self, path: Path) -> None:
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["t_s", *self.state_names, *self.input_names])
            for i in range(self.t.shape[0]):
                w.writerow([repr(float(self.t[i])), *map(repr, self.x[i].tolist()),
                            *map(repr, self.u[i].tolist())])


Controller = Callable[[float, np.ndarray, np.ndarray], None]


def simulate(vehicle: Vehicle, x0: np.ndarray, u0: np.ndarray, dt: float, duration_s: float,
             events: Iterable[Event] = (), controller: Controller | None = None,
             record_every: int = 1) -> Trajectory:
    """Integrate with RK4 at ``dt``; events fire at the first step at or after their time.

    ``controller(t, x, u)`` may rewrite ``u`` in place before each step (an autopilot in tests
    and demos); inputs named by events are re-applied after it, so faults always win.
    """
    n = int(round(duration_s / dt))
    pending = sorted(events, key=lambda e: e.t_s)
    iu = vehicle.input_index
    for e in pending:
        unknown = set(e.inputs) - set(iu)
        if unknown:
            raise KeyError(f"{vehicle.name}: event at {e.t_s} s sets unknown input(s) "
                           f"{sorted(unknown)}; inputs are {', '.join(vehicle.input_names)}")
    x = np.array(x0, dtype=np.float64)
    u = np.array(u0, dtype=np.float64)
    forced: dict[int, float] = {}
    m = n // record_every + 1
    T = np.empty(m)
    X = np.empty((m, vehicle.n_state))
    Uh = np.empty((m, vehicle.n_input))
    j = 0
    for k in range(n + 1):
        t = k * dt
        while pending and pending[0].t_s <= t + 1e-9:
            for name, value in pending.pop(0).inputs.items():
                forced[iu[name]] = float(value)
                u[iu[name]] = float(value)
        if controller is not None:
            controller(t, x, u)
            for i, value in forced.items():
                u[i] = value
        if k % record_every == 0:
            T[j] = t
            X[j] = x
            Uh[j] = u
            j += 1
        if k < n:
            vehicle.step_inplace(x, u, dt, 1)
    return Trajectory(T[:j], X[:j], Uh[:j], vehicle.state_names, vehicle.input_names,
                      {"vehicle": vehicle.name, "dt_s": dt})
