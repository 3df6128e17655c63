"""Casualty scenarios for SOE sweeps: an accident and its recovery from a level trim.

A :class:`Scenario` is a fault that occurs at ``onset_s`` (inputs set then) and a recovery that
the crew applies ``delay_s`` later (more inputs set then), run for ``duration_s`` at ``dt_s``.
The three casualties of the SOE (DESIGN.md "The SOE"):

- :func:`jam_dive`: the stern planes jam towards dive; recovery by crash stop (full astern),
  sail planes full rise and (optionally) an MBT blow. The peak depth and pitch matter.
- :func:`flooding`: a hole opens in a compartment; recovery by an emergency rise (blow the MBTs,
  planes full rise, ahead rpm). The peak depth matters.
- :func:`jam_rise`: the stern planes jam towards rise near the surface; recovery by crash stop
  and sail planes full dive. The shallowest depth (broach) matters.

:func:`run_batch` runs one scenario for many (speed, depth) starts at once with the vehicle's
batch integrator and records, per row, the depth and pitch extrema and their times. Rows are
independent: a row's result does not depend on the other rows of the batch, which is what
lets the SOE builder chunk its sweep freely and still get bit-identical tables.
:func:`history` runs one row as a recorded time history (``sim.simulate``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim.simulate import Event, Trajectory, simulate
from sim.trim import KNOT, trim_level
from sim.vehicle import Vehicle, new_extrema

KINDS = ("jam_dive", "flooding", "jam_rise")
PLANE_ORDERS = ("full_rise", "full_dive", "hold")


@dataclass(frozen=True)
class PitchHold:
    """A sampled planesman: after the recovery, order the named planes to hold a pitch angle.

    Plane order (positive = dive) δ = clip(k_theta·(θ − pitch_rad) + k_q·q, ±max_rad), taken
    at the start of every block of the run (``Scenario.block_s``) and held in between, as a
    helmsman steering by the inclinometer would. Planes that are jammed do not respond.
    """

    pitch_rad: float
    k_theta: float = 2.0
    k_q: float = 10.0
    planes: tuple[str, ...] = ("stern_plane", "sail_plane")

    def as_dict(self) -> dict:
        return {"pitch_rad": self.pitch_rad, "k_theta": self.k_theta, "k_q": self.k_q,
                "planes": list(self.planes)}


@dataclass(frozen=True)
class Scenario:
    """A casualty and its recovery as timed input changes (input names of the vehicle).

    ``fault`` inputs are set at ``onset_s``, ``recovery`` inputs at ``onset_s + delay_s``; an
    optional ``pitch_hold`` planesman acts from the recovery on. The run lasts ``duration_s``
    at RK4 step ``dt_s``, integrated in blocks of ``block_s`` (the planesman's sample period).
    """

    name: str
    kind: str
    onset_s: float
    fault: dict[str, float]
    delay_s: float
    recovery: dict[str, float]
    duration_s: float
    dt_s: float = 0.05
    block_s: float = 1.0
    pitch_hold: PitchHold | None = None
    description: str = ""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"scenario {self.name!r}: kind must be one of {KINDS}, "
                             f"got {self.kind!r}")
        if self.dt_s <= 0.0 or self.onset_s < 0.0 or self.delay_s < 0.0 or self.block_s <= 0:
            raise ValueError(f"scenario {self.name!r}: dt_s > 0, block_s > 0, onset_s ≥ 0 and "
                             "delay_s ≥ 0")
        if self.onset_s + self.delay_s > self.duration_s:
            raise ValueError(f"scenario {self.name!r}: recovery at "
                             f"{self.onset_s + self.delay_s} s is after the end of the run "
                             f"({self.duration_s} s)")
        if self.pitch_hold is not None:
            both = [p for p in self.pitch_hold.planes if f"{p}_cmd_rad" in self.recovery]
            if both:
                raise ValueError(f"scenario {self.name!r}: {both} both ordered by the recovery "
                                 "and steered by the pitch hold")

    @property
    def recovery_s(self) -> float:
        """Time at which the recovery is applied."""
        return self.onset_s + self.delay_s

    def step_counts(self) -> tuple[int, int, int]:
        """Steps in the three segments: before the fault, fault only, after the recovery."""
        k_on = int(round(self.onset_s / self.dt_s))
        k_rec = int(round(self.recovery_s / self.dt_s))
        k_end = int(round(self.duration_s / self.dt_s))
        return k_on, k_rec - k_on, k_end - k_rec

    def events(self) -> list[Event]:
        """The scenario as ``sim.simulate`` events."""
        return [Event(self.onset_s, dict(self.fault)), Event(self.recovery_s, dict(self.recovery))]

    def as_dict(self) -> dict:
        return {"name": self.name, "kind": self.kind, "onset_s": self.onset_s,
                "fault": dict(self.fault), "delay_s": self.delay_s,
                "recovery_s": self.recovery_s, "recovery": dict(self.recovery),
                "duration_s": self.duration_s, "dt_s": self.dt_s, "block_s": self.block_s,
                "pitch_hold": None if self.pitch_hold is None else self.pitch_hold.as_dict(),
                "description": self.description}


def _check_inputs(vehicle: Vehicle, name: str, inputs: dict[str, float]) -> None:
    unknown = sorted(set(inputs) - set(vehicle.input_index))
    if unknown:
        raise KeyError(f"{vehicle.name}: scenario {name!r} sets unknown input(s) {unknown}; "
                       f"inputs are {', '.join(vehicle.input_names)}")


def _plane_cmd(vehicle: Vehicle, plane: str, order: str) -> dict[str, float]:
    if order not in PLANE_ORDERS:
        raise ValueError(f"{plane} order must be one of {PLANE_ORDERS}, got {order!r}")
    if order == "hold":
        return {}
    max_rad = vehicle.values[plane]["max_rad"]
    # positive plane angle = dive for both planes
    return {f"{plane}_cmd_rad": -max_rad if order == "full_rise" else max_rad}


def _blow(vehicle: Vehicle, tanks: tuple[str, ...] | list[str]) -> dict[str, float]:
    names = [t["name"] for t in vehicle.values["mbt"]]
    bad = [t for t in tanks if t not in names]
    if bad:
        raise ValueError(f"{vehicle.name}: unknown MBT group(s) {bad}; groups are {names}")
    return {f"blow_{t}": 1.0 for t in tanks}


def recovery_inputs(vehicle: Vehicle, *, crash_stop: bool = False, ahead_rpm: float | None = None,
                    sail_planes: str = "hold", stern_planes: str = "hold",
                    blow: tuple[str, ...] | list[str] = ()) -> dict[str, float]:
    """The input changes of a recovery.

    crash_stop: full astern (rpm_cmd = −rpm_max; the shaft drive limits torque and power).
    ahead_rpm: an ahead order instead (emergency rise). sail_planes / stern_planes: "full_rise",
    "full_dive" or "hold". blow: MBT groups whose blow valves open fully.
    """
    if crash_stop and ahead_rpm is not None:
        raise ValueError("a recovery is either a crash stop or an ahead order, not both")
    rec: dict[str, float] = {}
    if crash_stop:
        rec["rpm_cmd"] = -vehicle.values["shaft"]["rpm_max"]
    elif ahead_rpm is not None:
        rec["rpm_cmd"] = float(ahead_rpm)
    rec.update(_plane_cmd(vehicle, "sail_plane", sail_planes))
    rec.update(_plane_cmd(vehicle, "stern_plane", stern_planes))
    rec.update(_blow(vehicle, blow))
    return rec


def _finish(vehicle: Vehicle, name: str, kind: str, fault: dict, delay_s: float, rec: dict,
            text: str, onset_s: float, duration_s: float, dt_s: float, block_s: float,
            pitch_hold: PitchHold | None) -> Scenario:
    if pitch_hold is not None:
        for p in pitch_hold.planes:
            if p not in ("stern_plane", "sail_plane"):
                raise ValueError(f"pitch hold planes are stern_plane / sail_plane, got {p!r}")
            rec.pop(f"{p}_cmd_rad", None)
        text += (f"; planesman holds {np.degrees(pitch_hold.pitch_rad):+.0f}° pitch with "
                 + " and ".join(p.replace("_", " ") + "s" for p in pitch_hold.planes))
    s = Scenario(name, kind, float(onset_s), fault, float(delay_s), rec, float(duration_s),
                 float(dt_s), float(block_s), pitch_hold, text)
    _check_inputs(vehicle, name, {**s.fault, **s.recovery})
    return s


def jam_dive(vehicle: Vehicle, jam_rad: float, delay_s: float, *, crash_stop: bool = True,
             sail_planes: str = "full_rise", blow: tuple[str, ...] | list[str] = ("fwd", "aft"),
             pitch_hold: PitchHold | None = None, onset_s: float = 5.0,
             duration_s: float = 120.0, dt_s: float = 0.05, block_s: float = 1.0,
             name: str = "jam_dive") -> Scenario:
    """Stern planes jam at ``+|jam_rad|`` (dive); after ``delay_s`` the recovery is applied:
    crash stop (or not), sail planes ``sail_planes``, blow the ``blow`` MBT groups."""
    fault = {"stern_plane_jammed": 1.0, "stern_plane_jam_rad": abs(float(jam_rad))}
    rec = recovery_inputs(vehicle, crash_stop=crash_stop, sail_planes=sail_planes, blow=blow)
    text = (f"stern planes jam at {np.degrees(abs(jam_rad)):.1f}° dive; after {delay_s:g} s: "
            f"{describe_recovery(rec)}")
    return _finish(vehicle, name, "jam_dive", fault, delay_s, rec, text, onset_s, duration_s,
                   dt_s, block_s, pitch_hold)


def jam_rise(vehicle: Vehicle, jam_rad: float, delay_s: float, *, crash_stop: bool = True,
             sail_planes: str = "full_dive", blow: tuple[str, ...] | list[str] = (),
             pitch_hold: PitchHold | None = None, onset_s: float = 5.0,
             duration_s: float = 90.0, dt_s: float = 0.05, block_s: float = 1.0,
             name: str = "jam_rise") -> Scenario:
    """Stern planes jam at ``−|jam_rad|`` (rise); after ``delay_s`` the recovery is applied:
    crash stop (or not), sail planes ``sail_planes``, blow the ``blow`` MBT groups (none)."""
    fault = {"stern_plane_jammed": 1.0, "stern_plane_jam_rad": -abs(float(jam_rad))}
    rec = recovery_inputs(vehicle, crash_stop=crash_stop, sail_planes=sail_planes, blow=blow)
    text = (f"stern planes jam at {np.degrees(abs(jam_rad)):.1f}° rise; after {delay_s:g} s: "
            f"{describe_recovery(rec)}")
    return _finish(vehicle, name, "jam_rise", fault, delay_s, rec, text, onset_s, duration_s,
                   dt_s, block_s, pitch_hold)


def flooding(vehicle: Vehicle, compartment: str, hole_area_m2: float, delay_s: float, *,
             blow: tuple[str, ...] | list[str] | None = None, planes: str = "full_rise",
             ahead_rpm: float | None = None, pitch_hold: PitchHold | None = None,
             onset_s: float = 5.0, duration_s: float = 180.0, dt_s: float = 0.05,
             block_s: float = 1.0, name: str = "flooding") -> Scenario:
    """A hole of ``hole_area_m2`` opens in ``compartment``; after ``delay_s`` an emergency rise.

    The emergency rise blows ``blow`` (default: every MBT group), puts stern and sail planes to
    ``planes`` (or lets a ``pitch_hold`` planesman steer them) and orders ``ahead_rpm``
    (default: full ahead, rpm_max). The hole stays open.
    """
    comps = [c["name"] for c in vehicle.values["compartment"]]
    if compartment not in comps:
        raise ValueError(f"{vehicle.name}: unknown compartment {compartment!r}; "
                         f"compartments are {comps}")
    if hole_area_m2 < 0.0:
        raise ValueError("hole_area_m2 must be ≥ 0")
    if blow is None:
        blow = tuple(t["name"] for t in vehicle.values["mbt"])
    if ahead_rpm is None:
        ahead_rpm = vehicle.values["shaft"]["rpm_max"]
    fault = {f"hole_area_m2_{compartment}": float(hole_area_m2)}
    rec = recovery_inputs(vehicle, ahead_rpm=ahead_rpm, sail_planes=planes,
                          stern_planes=planes, blow=blow)
    text = (f"{hole_area_m2:g} m² hole in the {compartment} compartment; after {delay_s:g} s: "
            f"{describe_recovery(rec)}")
    return _finish(vehicle, name, "flooding", fault, delay_s, rec, text, onset_s, duration_s,
                   dt_s, block_s, pitch_hold)


def describe_recovery(rec: dict[str, float]) -> str:
    parts = []
    if "rpm_cmd" in rec:
        parts.append("crash stop" if rec["rpm_cmd"] < 0 else f"ahead {rec['rpm_cmd']:g} rpm")
    for plane in ("sail_plane", "stern_plane"):
        k = f"{plane}_cmd_rad"
        if k in rec:
            parts.append(f"{plane.replace('_', ' ')}s full {'rise' if rec[k] < 0 else 'dive'}")
    blown = [k[5:] for k in rec if k.startswith("blow_")]
    if blown:
        parts.append("blow " + " and ".join(blown) + " MBTs")
    return ", ".join(parts) or "none"


# ---------------------------------------------------------------------------------------------
# Level starts
# ---------------------------------------------------------------------------------------------

_TRIMS: dict[tuple[str, str, float], tuple[np.ndarray, np.ndarray]] = {}


def level_start(vehicle: Vehicle, speed_kn: float, depth_m: float) -> tuple[np.ndarray, np.ndarray]:
    """State and input of a level trim at ``speed_kn`` and ``depth_m``.

    The trim is solved once per speed (at 100 m, deep enough that the hull is fully submerged
    and the hydrostatics do not depend on depth) and the depth is then set, so every start at
    one speed shares the same trimmed rpm and plane angles whichever depth or process asks.
    """
    key = (vehicle.sha256, vehicle.name, float(speed_kn))
    if key not in _TRIMS:
        tr = trim_level(vehicle, float(speed_kn), 100.0)
        _TRIMS[key] = (tr.x.copy(), tr.u.copy())
    x, u = _TRIMS[key]
    x = x.copy()
    x[vehicle.state_index["z_m"]] = float(depth_m)
    return x, u.copy()


def level_starts(vehicle: Vehicle, speeds_kn, depths_m) -> tuple[np.ndarray, np.ndarray]:
    """Rows (X, U) of level trims for paired arrays of speeds (kn) and depths (m)."""
    speeds = np.asarray(speeds_kn, dtype=float).ravel()
    depths = np.asarray(depths_m, dtype=float).ravel()
    if speeds.shape != depths.shape:
        speeds, depths = np.broadcast_arrays(speeds, depths)
    X = np.empty((speeds.size, vehicle.n_state))
    U = np.empty((speeds.size, vehicle.n_input))
    for i, (s, d) in enumerate(zip(speeds, depths, strict=True)):
        X[i], U[i] = level_start(vehicle, s, d)
    return X, U


# ---------------------------------------------------------------------------------------------
# Batch runs
# ---------------------------------------------------------------------------------------------

# Why a row's run ended (Outcome.end).
END_DURATION, END_SURFACE, END_DEPTH, END_PITCH = 0, 1, 2, 3
END_NAMES = ("duration", "surface", "depth", "pitch")


@dataclass
class Outcome:
    """Per-row results of a batch run (arrays of shape (N,), SI units, depth positive down).

    z_max_m / t_z_max_s: deepest depth and when; z_min_m / t_z_min_s: shallowest depth and
    when; theta_max_rad / theta_min_rad: most nose-up / nose-down pitch; all from t = 0 to the
    end of the row's run. end: why the run ended (END_NAMES: the full duration, reached the
    surface threshold, passed the stop depth, passed the stop pitch) and t_end_s when.
    z_end_m, u_end_mps: depth and surge speed at the end. recovery_s: when the recovery began.
    """

    z_max_m: np.ndarray
    t_z_max_s: np.ndarray
    z_min_m: np.ndarray
    t_z_min_s: np.ndarray
    theta_max_rad: np.ndarray
    theta_min_rad: np.ndarray
    z_end_m: np.ndarray
    u_end_mps: np.ndarray
    end: np.ndarray
    t_end_s: np.ndarray
    recovery_s: float
    meta: dict = field(default_factory=dict)

    FIELDS = ("z_max_m", "t_z_max_s", "z_min_m", "t_z_min_s", "theta_max_rad", "theta_min_rad",
              "z_end_m", "u_end_mps", "end", "t_end_s")

    @property
    def pitch_peak_rad(self) -> np.ndarray:
        """Largest |θ| during the run."""
        return np.maximum(np.abs(self.theta_max_rad), np.abs(self.theta_min_rad))

    def row(self, i: int) -> dict:
        d = {k: float(getattr(self, k)[i]) for k in self.FIELDS if k != "end"}
        d["end"] = END_NAMES[int(self.end[i])]
        return d


def apply_inputs(vehicle: Vehicle, U: np.ndarray, inputs: dict[str, float]) -> None:
    """Set the named inputs in every row of U."""
    iu = vehicle.input_index
    for k, v in inputs.items():
        U[:, iu[k]] = v


def _pitch_hold_inputs(vehicle: Vehicle, hold: PitchHold, X: np.ndarray, U: np.ndarray) -> None:
    ith, iq = vehicle.state_index["theta_rad"], vehicle.state_index["q_radps"]
    demand = hold.k_theta * (X[:, ith] - hold.pitch_rad) + hold.k_q * X[:, iq]
    for plane in hold.planes:
        lim = vehicle.values[plane]["max_rad"]
        U[:, vehicle.input_index[f"{plane}_cmd_rad"]] = np.clip(demand, -lim, lim)


def run_batch(vehicle: Vehicle, scenario: Scenario, X0: np.ndarray, U0: np.ndarray, *,
              surface_m: float | None = None, z_stop_m: float | None = None,
              pitch_stop_rad: float | None = None) -> Outcome:
    """Run ``scenario`` from every row of (X0, U0) at once; return the per-row extrema.

    Integrates with ``Vehicle.step_batch_track`` in blocks of ``scenario.block_s`` (the
    planesman of a pitch hold acts at the start of each block). After each block a row ends
    once, after the fault's onset, its depth is above ``surface_m`` (it reached the surface:
    what follows is on the surface, which the model does not cover), below ``z_stop_m`` or its
    |pitch| beyond ``pitch_stop_rad`` (the outcome is decided: a sweep need not run it on).
    Ended rows leave the batch; rows never interact, so each row's result is the same whatever
    else is in the batch. X0 and U0 are not modified.
    """
    X = np.ascontiguousarray(X0, dtype=np.float64).copy()
    U = np.ascontiguousarray(U0, dtype=np.float64).copy()
    if X.ndim != 2 or X.shape[1] != vehicle.n_state or U.shape != (X.shape[0], vehicle.n_input):
        raise ValueError(f"{vehicle.name}: X0 must be (N, {vehicle.n_state}) and U0 "
                         f"(N, {vehicle.n_input}); got {X.shape} and {U.shape}")
    n = X.shape[0]
    iz, ith, iu_ = (vehicle.state_index[k] for k in ("z_m", "theta_rad", "u_mps"))
    ext = new_extrema(n)
    ext[:, 0] = ext[:, 2] = X[:, iz]
    ext[:, 1] = ext[:, 3] = 0.0
    ext[:, 4] = ext[:, 5] = X[:, ith]
    end = np.full(n, END_DURATION, dtype=np.int64)
    t_end = np.full(n, scenario.duration_s)
    X_out, ext_out = X.copy(), ext.copy()

    dt = scenario.dt_s
    block = max(1, int(round(scenario.block_s / dt)))
    k_on, k_fault, k_rest = scenario.step_counts()
    k_rec, k_end = k_on + k_fault, k_on + k_fault + k_rest
    rows = np.arange(n)
    k = 0
    while k < k_end and rows.size:
        if k == k_on:
            apply_inputs(vehicle, U, scenario.fault)
        if k == k_rec:
            apply_inputs(vehicle, U, scenario.recovery)
        if k >= k_rec and scenario.pitch_hold is not None:
            _pitch_hold_inputs(vehicle, scenario.pitch_hold, X, U)
        nxt = min(k_end, (k // block + 1) * block)
        for event in (k_on, k_rec):
            if k < event < nxt:
                nxt = event
        vehicle.step_batch_track(X, U, dt, nxt - k, k * dt, "z_m", "theta_rad", ext)
        k = nxt
        if k <= k_on:
            continue
        code = np.full(rows.size, -1, dtype=np.int64)
        if surface_m is not None:
            code[X[:, iz] < surface_m] = END_SURFACE
        if pitch_stop_rad is not None:
            code[(code < 0) & (np.abs(X[:, ith]) > pitch_stop_rad)] = END_PITCH
        if z_stop_m is not None:
            code[(code < 0) & (X[:, iz] > z_stop_m)] = END_DEPTH
        done = code >= 0
        if done.any():
            ids = rows[done]
            end[ids] = code[done]
            t_end[ids] = k * dt
            X_out[ids] = X[done]
            ext_out[ids] = ext[done]
            keep = ~done
            rows = rows[keep]
            X = np.ascontiguousarray(X[keep])
            U = np.ascontiguousarray(U[keep])
            ext = np.ascontiguousarray(ext[keep])
    X_out[rows] = X
    ext_out[rows] = ext
    return Outcome(z_max_m=ext_out[:, 0], t_z_max_s=ext_out[:, 1],
                   z_min_m=ext_out[:, 2], t_z_min_s=ext_out[:, 3],
                   theta_max_rad=ext_out[:, 4], theta_min_rad=ext_out[:, 5],
                   z_end_m=X_out[:, iz], u_end_mps=X_out[:, iu_], end=end, t_end_s=t_end,
                   recovery_s=scenario.recovery_s,
                   meta={"scenario": scenario.name, "kind": scenario.kind})


def run(vehicle: Vehicle, scenario: Scenario, speeds_kn, depths_m, **stops) -> Outcome:
    """Trim level at each (speed, depth) pair and run ``scenario`` from all of them at once."""
    X, U = level_starts(vehicle, speeds_kn, depths_m)
    return run_batch(vehicle, scenario, X, U, **stops)


def history(vehicle: Vehicle, scenario: Scenario, speed_kn: float, depth_m: float,
            record_every: int = 10, duration_s: float | None = None) -> Trajectory:
    """A recorded time history of one run: the same start, inputs and planesman as
    :func:`run_batch` (which it reproduces step for step), up to ``duration_s``.
    """
    x0, u0 = level_start(vehicle, speed_kn, depth_m)
    dt = scenario.dt_s
    block = max(1, int(round(scenario.block_s / dt)))
    k_on, k_fault, _ = scenario.step_counts()
    k_rec = k_on + k_fault
    hold = scenario.pitch_hold

    def controller(t, x, u):
        # simulate() keeps u between steps, so the sampled order holds until the next sample
        k = int(round(t / dt))
        if k >= k_rec and (k % block == 0 or k == k_rec):
            _pitch_hold_inputs(vehicle, hold, x[None, :], u[None, :])

    dur = scenario.duration_s if duration_s is None else duration_s
    # sim.simulate re-applies event inputs after the controller; a pitch hold's planes are never
    # among the recovery's inputs (Scenario checks), so the planesman's orders stand.
    traj = simulate(vehicle, x0, u0, dt, dur, events=scenario.events(),
                    controller=controller if hold is not None else None,
                    record_every=record_every)
    traj.meta.update({"scenario": scenario.as_dict(), "speed_kn": float(speed_kn),
                      "depth_m": float(depth_m), "speed_mps": float(speed_kn) * KNOT})
    return traj
