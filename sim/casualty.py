"""Casualty scenarios for SOE sweeps: an accident and its recovery from a level trim.

A :class:`Scenario` is a fault that occurs at ``onset_s`` (inputs set then) and a recovery that
the crew applies ``delay_s`` later (more inputs set then), run for ``duration_s`` at ``dt_s``.
The three casualties of the SOE (DESIGN.md "The SOE"):

- :func:`jam_dive`: the stern planes jam towards dive; recovery by crash stop (full astern),
  sail planes full rise and (optionally) an MBT blow. The peak depth and pitch matter.
- :func:`flooding`: a hole opens in a compartment; recovery by an emergency rise (blow the MBTs,
  planes full rise, ahead rpm; the crew may steer the pitch with the blow and vent valves,
  :class:`BlowControl`). The peak depth matters.
- :func:`jam_rise`: the stern planes jam towards rise near the surface; recovery by crash stop
  and sail planes full dive. The shallowest depth (broach) matters.

The crew acts at fixed instants: the fault, the recovery and then once every ``block_s`` (a
sampled planesman, :class:`PitchHold`, the blow and vent valves of :class:`BlowControl`, and
the order to stop the shaft once a crash stop has taken the headway off). Between those
instants the inputs are held and the vehicle's batch integrator advances every row.

:func:`run_batch` runs one scenario for many (speed, depth) starts at once and records, per
row, the depth and pitch extrema and their times. Rows never interact: a row's result does not
depend on the other rows of the batch or on how the steps are split into calls, which is what
lets the SOE builder chunk its sweep freely and still get bit-identical tables.
:func:`history` records one row's time history along exactly the same path.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from subeps.sim.simulate import Trajectory
from subeps.sim.trim import KNOT, trim_level
from subeps.sim.vehicle import Vehicle, new_extrema

KINDS = ("jam_dive", "flooding", "jam_rise")
PLANE_ORDERS = ("full_rise", "full_dive", "hold")
PLANES = ("stern_plane", "sail_plane")


@dataclass(frozen=True)
class PitchHold:
    """A sampled planesman: after the recovery, order the named planes to hold a pitch angle.

    Plane order (positive = dive) δ = clip(k_theta·(θ − pitch_rad) + k_q·q, ±max_rad), taken
    at every crew instant (``Scenario.block_s``) and held in between, as a planesman steering by
    the inclinometer would. Far below the target this is "planes full rise"; it stops the
    boat pitching past the target. Jammed planes do not respond.
    """

    pitch_rad: float
    k_theta: float = 2.0
    k_q: float = 10.0
    planes: tuple[str, ...] = PLANES

    def __post_init__(self):
        bad = [p for p in self.planes if p not in PLANES]
        if bad:
            raise ValueError(f"pitch hold planes must be among {PLANES}, got {bad}")

    def as_dict(self) -> dict:
        return {"pitch_rad": self.pitch_rad, "k_theta": self.k_theta, "k_q": self.k_q,
                "planes": list(self.planes)}


@dataclass(frozen=True)
class BlowControl:
    """The crew steering the pitch with the MBT blow and vent valves during an emergency rise.

    At every crew instant (from the recovery on) the predicted pitch θ_p = θ + lead_s·q sets
    the valves of the ``bow`` and ``stern`` MBT groups (open = 1, shut = 0), held in between:

    - bow groups: blow open while θ_p < bow_shut_rad, vent open while θ_p > bow_vent_rad;
    - stern groups: blow open while θ_p > stern_open_rad, vent open while θ_p < stern_vent_rad.

    Air forward lifts the bow and air aft the stern (each group's buoyancy ≈ 1.5 MN at ±26 m:
    ≈ 4·10⁷ N·m, the size of the Munk moment of a fast rise), so the boat is brought to and
    held in the up-angle band [stern_open, bow_shut] by the blow itself instead of being left
    to the Munk moment (Z_ẇ − X_u̇)·u·w, which the planes cannot hold at low speed. A shut
    blow valve also keeps the bank's air for later in the rise, where it expands more.
    """

    bow_shut_rad: float
    stern_open_rad: float
    stern_vent_rad: float
    bow_vent_rad: float
    lead_s: float
    bow: tuple[str, ...]
    stern: tuple[str, ...]

    def __post_init__(self):
        if not self.stern_vent_rad <= self.stern_open_rad:
            raise ValueError("blow control: the stern vent must open at or below the angle "
                             "at which the stern blow opens (stern_vent_rad ≤ stern_open_rad)")
        if not self.bow_shut_rad <= self.bow_vent_rad:
            raise ValueError("blow control: the bow vent must open at or above the angle at "
                             "which the bow blow shuts (bow_shut_rad ≤ bow_vent_rad)")
        if self.lead_s < 0.0:
            raise ValueError("blow control: lead_s must be ≥ 0")
        if set(self.bow) & set(self.stern) or not (self.bow or self.stern):
            raise ValueError("blow control: needs bow and/or stern MBT groups, none in both")

    @property
    def groups(self) -> tuple[str, ...]:
        return self.bow + self.stern

    def valves(self, theta: np.ndarray, q: np.ndarray) -> dict[str, np.ndarray]:
        """Valve openings (0 or 1) per row for pitch ``theta`` and pitch rate ``q``."""
        th = theta + self.lead_s * q
        out: dict[str, np.ndarray] = {}
        for g in self.bow:
            out[f"blow_{g}"] = (th < self.bow_shut_rad).astype(np.float64)
            out[f"vent_{g}"] = (th > self.bow_vent_rad).astype(np.float64)
        for g in self.stern:
            out[f"blow_{g}"] = (th > self.stern_open_rad).astype(np.float64)
            out[f"vent_{g}"] = (th < self.stern_vent_rad).astype(np.float64)
        return out

    def as_dict(self) -> dict:
        return {"bow_shut_rad": self.bow_shut_rad, "stern_open_rad": self.stern_open_rad,
                "stern_vent_rad": self.stern_vent_rad, "bow_vent_rad": self.bow_vent_rad,
                "lead_s": self.lead_s, "bow": list(self.bow), "stern": list(self.stern)}


def bow_and_stern_groups(vehicle: Vehicle, groups) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Split MBT ``groups`` into those forward (x > 0) and aft (x < 0) of midships."""
    x = {t["name"]: float(t["x_m"]) for t in vehicle.values["mbt"]}
    bad = [g for g in groups if g not in x]
    if bad:
        raise ValueError(f"{vehicle.name}: unknown MBT group(s) {bad}; groups are {list(x)}")
    mid = [g for g in groups if x[g] == 0.0]
    if mid:
        raise ValueError(f"{vehicle.name}: MBT group(s) {mid} at midships steer no pitch")
    return (tuple(g for g in groups if x[g] > 0.0), tuple(g for g in groups if x[g] < 0.0))


@dataclass(frozen=True)
class Scenario:
    """A casualty and its recovery as timed input changes (input names of the vehicle).

    ``fault`` inputs are set at ``onset_s``, ``recovery`` inputs at ``onset_s + delay_s``.
    From the recovery on, at every crew instant (every ``block_s``): an optional ``pitch_hold``
    planesman orders its planes, an optional ``blow_control`` sets the blow and vent valves of
    its MBT groups (which the recovery must blow), and if ``stop_shaft_below_mps`` is set the
    shaft is stopped (rpm_cmd = 0, for good) once the surge speed has fallen below it — a crash
    stop is "full astern until the way is off", not a run astern. The run lasts ``duration_s``
    at RK4 step ``dt_s``.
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
    stop_shaft_below_mps: float | None = None
    description: str = ""
    blow_control: BlowControl | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"scenario {self.name!r}: kind must be one of {KINDS}, "
                             f"got {self.kind!r}")
        if self.dt_s <= 0.0 or self.onset_s < 0.0 or self.delay_s < 0.0 or self.block_s <= 0:
            raise ValueError(f"scenario {self.name!r}: need dt_s > 0, block_s > 0, "
                             "onset_s ≥ 0 and delay_s ≥ 0")
        if self.onset_s + self.delay_s > self.duration_s:
            raise ValueError(f"scenario {self.name!r}: recovery at "
                             f"{self.onset_s + self.delay_s} s is after the end of the run "
                             f"({self.duration_s} s)")
        if self.pitch_hold is not None:
            both = [p for p in self.pitch_hold.planes if f"{p}_cmd_rad" in self.recovery]
            if both:
                raise ValueError(f"scenario {self.name!r}: {both} both ordered by the recovery "
                                 "and steered by the pitch hold")
        if self.blow_control is not None:
            unblown = [g for g in self.blow_control.groups if f"blow_{g}" not in self.recovery]
            if unblown:
                raise ValueError(f"scenario {self.name!r}: blow control steers MBT group(s) "
                                 f"{unblown} that the recovery does not blow")

    @property
    def recovery_s(self) -> float:
        """Time at which the recovery is applied."""
        return self.onset_s + self.delay_s

    def step_marks(self) -> tuple[int, int, int, int]:
        """(onset, recovery, end, block) in integration steps."""
        k_on = int(round(self.onset_s / self.dt_s))
        k_rec = int(round(self.recovery_s / self.dt_s))
        k_end = int(round(self.duration_s / self.dt_s))
        return k_on, k_rec, k_end, max(1, int(round(self.block_s / self.dt_s)))

    def instants(self) -> list[int]:
        """Steps at which the crew acts (and a sweep checks for ended rows), plus the end."""
        k_on, k_rec, k_end, block = self.step_marks()
        ks = set(range(0, k_end, block)) | {k_on, k_rec, k_end}
        return sorted(k for k in ks if k <= k_end)

    def as_dict(self) -> dict:
        return {"name": self.name, "kind": self.kind, "onset_s": self.onset_s,
                "fault": dict(self.fault), "delay_s": self.delay_s,
                "recovery_s": self.recovery_s, "recovery": dict(self.recovery),
                "duration_s": self.duration_s, "dt_s": self.dt_s, "block_s": self.block_s,
                "pitch_hold": None if self.pitch_hold is None else self.pitch_hold.as_dict(),
                "stop_shaft_below_mps": self.stop_shaft_below_mps,
                "blow_control": (None if self.blow_control is None
                                 else self.blow_control.as_dict()),
                "description": self.description}


# ---------------------------------------------------------------------------------------------
# The three casualties
# ---------------------------------------------------------------------------------------------

def _plane_cmd(vehicle: Vehicle, plane: str, order: str) -> dict[str, float]:
    if order not in PLANE_ORDERS:
        raise ValueError(f"{plane} order must be one of {PLANE_ORDERS}, got {order!r}")
    if order == "hold":
        return {}
    max_rad = vehicle.values[plane]["max_rad"]
    # positive plane angle = dive for both planes
    return {f"{plane}_cmd_rad": -max_rad if order == "full_rise" else max_rad}


def _blow(vehicle: Vehicle, tanks) -> dict[str, float]:
    names = [t["name"] for t in vehicle.values["mbt"]]
    bad = [t for t in tanks if t not in names]
    if bad:
        raise ValueError(f"{vehicle.name}: unknown MBT group(s) {bad}; groups are {names}")
    return {f"blow_{t}": 1.0 for t in tanks}


def recovery_inputs(vehicle: Vehicle, *, crash_stop: bool = False, ahead_rpm: float | None = None,
                    sail_planes: str = "hold", stern_planes: str = "hold",
                    blow=()) -> dict[str, float]:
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


def describe_recovery(rec: dict[str, float]) -> str:
    parts = []
    if "rpm_cmd" in rec:
        parts.append("crash stop" if rec["rpm_cmd"] < 0 else f"ahead {rec['rpm_cmd']:g} rpm")
    for plane in PLANES:
        k = f"{plane}_cmd_rad"
        if k in rec:
            parts.append(f"{plane.replace('_', ' ')}s full {'rise' if rec[k] < 0 else 'dive'}")
    blown = [k[5:] for k in rec if k.startswith("blow_")]
    if blown:
        parts.append("blow " + " and ".join(blown) + " MBTs")
    return ", ".join(parts) or "none"


def _finish(vehicle: Vehicle, name: str, kind: str, fault: dict, delay_s: float, rec: dict,
            text: str, *, onset_s: float = 5.0, duration_s: float = 120.0, dt_s: float = 0.05,
            block_s: float = 1.0, pitch_hold: PitchHold | None = None,
            stop_shaft_below_mps: float | None = None,
            blow_control: BlowControl | None = None) -> Scenario:
    if pitch_hold is not None:
        for p in pitch_hold.planes:
            rec.pop(f"{p}_cmd_rad", None)
        text += (f"; planes steered to hold {np.degrees(pitch_hold.pitch_rad):+.0f}° pitch ("
                 + ", ".join(p.replace("_", " ") + "s" for p in pitch_hold.planes) + ")")
    if stop_shaft_below_mps is not None:
        text += f"; shaft stopped once u < {stop_shaft_below_mps:g} m/s"
    valves: list[str] = []
    if blow_control is not None:
        b = blow_control
        text += (f"; blow valves steer the pitch (bow blow below {np.degrees(b.bow_shut_rad):g}°,"
                 f" stern blow above {np.degrees(b.stern_open_rad):g}°, stern vent below "
                 f"{np.degrees(b.stern_vent_rad):g}°, bow vent above "
                 f"{np.degrees(b.bow_vent_rad):g}°, {b.lead_s:g} s rate lead)")
        valves = [f"{v}_{g}" for g in b.groups for v in ("blow", "vent")]
    s = Scenario(name, kind, float(onset_s), fault, float(delay_s), rec, float(duration_s),
                 float(dt_s), float(block_s), pitch_hold,
                 None if stop_shaft_below_mps is None else float(stop_shaft_below_mps), text,
                 blow_control)
    unknown = sorted(k for k in [*s.fault, *s.recovery, *valves] if k not in vehicle.input_index)
    if unknown:
        raise KeyError(f"{vehicle.name}: scenario {name!r} sets unknown input(s) {unknown}; "
                       f"inputs are {', '.join(vehicle.input_names)}")
    return s


def jam_dive(vehicle: Vehicle, jam_rad: float, delay_s: float, *, crash_stop: bool = True,
             sail_planes: str = "full_rise", blow=("fwd", "aft"), name: str = "jam_dive",
             **run) -> Scenario:
    """Stern planes jam at ``+|jam_rad|`` (dive); after ``delay_s`` the recovery: crash stop (or
    not), sail planes ``sail_planes``, blow the ``blow`` MBT groups.

    ``run``: onset_s, duration_s, dt_s, block_s, pitch_hold, stop_shaft_below_mps,
    blow_control (see :class:`Scenario`).
    """
    fault = {"stern_plane_jammed": 1.0, "stern_plane_jam_rad": abs(float(jam_rad))}
    rec = recovery_inputs(vehicle, crash_stop=crash_stop, sail_planes=sail_planes, blow=blow)
    text = (f"stern planes jam at {np.degrees(abs(jam_rad)):.1f}° dive; after {delay_s:g} s: "
            f"{describe_recovery(rec)}")
    return _finish(vehicle, name, "jam_dive", fault, delay_s, rec, text, **run)


def jam_rise(vehicle: Vehicle, jam_rad: float, delay_s: float, *, crash_stop: bool = True,
             sail_planes: str = "full_dive", blow=(), name: str = "jam_rise",
             **run) -> Scenario:
    """Stern planes jam at ``−|jam_rad|`` (rise); after ``delay_s`` the recovery: crash stop (or
    not), sail planes ``sail_planes``, blow the ``blow`` MBT groups (none by default)."""
    fault = {"stern_plane_jammed": 1.0, "stern_plane_jam_rad": -abs(float(jam_rad))}
    rec = recovery_inputs(vehicle, crash_stop=crash_stop, sail_planes=sail_planes, blow=blow)
    text = (f"stern planes jam at {np.degrees(abs(jam_rad)):.1f}° rise; after {delay_s:g} s: "
            f"{describe_recovery(rec)}")
    return _finish(vehicle, name, "jam_rise", fault, delay_s, rec, text, **run)


def flooding(vehicle: Vehicle, compartment: str, hole_area_m2: float, delay_s: float, *,
             blow=None, planes: str = "full_rise", ahead_rpm: float | None = None,
             name: str = "flooding", **run) -> Scenario:
    """A hole of ``hole_area_m2`` opens in ``compartment``; after ``delay_s`` an emergency rise.

    The emergency rise blows ``blow`` (default: every MBT group), puts stern and sail planes to
    ``planes`` (or lets a ``pitch_hold`` planesman steer them) and orders ``ahead_rpm``
    (default: full ahead, rpm_max); a ``blow_control`` then works the blow and vent valves to
    steer the pitch. The hole stays open.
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
    return _finish(vehicle, name, "flooding", fault, delay_s, rec, text, **run)


# ---------------------------------------------------------------------------------------------
# Level starts
# ---------------------------------------------------------------------------------------------

_TRIMS: dict[tuple[str, float], tuple[np.ndarray, np.ndarray]] = {}


def level_start(vehicle: Vehicle, speed_kn: float, depth_m: float) -> tuple[np.ndarray, np.ndarray]:
    """State and input of a level trim at ``speed_kn`` and ``depth_m``.

    The trim is solved once per speed at 100 m (deep enough that the hull is fully submerged;
    deeper the hydrostatics do not depend on depth) and the depth is then set, so every start
    at one speed shares the same trimmed rpm and plane angles whichever depth or process asks.
    """
    key = (vehicle.sha256, float(speed_kn))
    if key not in _TRIMS:
        tr = trim_level(vehicle, float(speed_kn), 100.0)
        _TRIMS[key] = (tr.x.copy(), tr.u.copy())
    x, u = _TRIMS[key]
    x = x.copy()
    x[vehicle.state_index["z_m"]] = float(depth_m)
    return x, u.copy()


def level_starts(vehicle: Vehicle, speeds_kn, depths_m) -> tuple[np.ndarray, np.ndarray]:
    """Rows (X, U) of level trims for (broadcast) arrays of speeds (kn) and depths (m)."""
    speeds, depths = np.broadcast_arrays(np.asarray(speeds_kn, dtype=float).ravel(),
                                         np.asarray(depths_m, dtype=float).ravel())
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


def _crew(vehicle: Vehicle, s: Scenario, k: int, X: np.ndarray, U: np.ndarray) -> None:
    """What the crew does at step k (a crew instant) to every row."""
    k_on, k_rec, _, _ = s.step_marks()
    if k == k_on:
        apply_inputs(vehicle, U, s.fault)
    if k == k_rec:
        apply_inputs(vehicle, U, s.recovery)
    if k < k_rec:
        return
    si, ui = vehicle.state_index, vehicle.input_index
    hold = s.pitch_hold
    if hold is not None:
        demand = hold.k_theta * (X[:, si["theta_rad"]] - hold.pitch_rad) \
            + hold.k_q * X[:, si["q_radps"]]
        for plane in hold.planes:
            lim = vehicle.values[plane]["max_rad"]
            U[:, ui[f"{plane}_cmd_rad"]] = np.clip(demand, -lim, lim)
    if s.stop_shaft_below_mps is not None:
        U[X[:, si["u_mps"]] < s.stop_shaft_below_mps, ui["rpm_cmd"]] = 0.0
    if s.blow_control is not None:
        valves = s.blow_control.valves(X[:, si["theta_rad"]], X[:, si["q_radps"]])
        for name, opening in valves.items():
            U[:, ui[name]] = opening


def _ended(vehicle: Vehicle, X: np.ndarray, surface_m=None, z_stop_m=None,
           pitch_stop_rad=None) -> np.ndarray:
    """Per row: −1 (runs on) or the END_* code of why it ends now."""
    iz, ith = vehicle.state_index["z_m"], vehicle.state_index["theta_rad"]
    code = np.full(X.shape[0], -1, dtype=np.int64)
    if surface_m is not None:
        code[X[:, iz] < surface_m] = END_SURFACE
    if pitch_stop_rad is not None:
        code[(code < 0) & (np.abs(X[:, ith]) > pitch_stop_rad)] = END_PITCH
    if z_stop_m is not None:
        code[(code < 0) & (X[:, iz] > z_stop_m)] = END_DEPTH
    return code


def run_batch(vehicle: Vehicle, scenario: Scenario, X0: np.ndarray, U0: np.ndarray, *,
              surface_m: float | None = None, z_stop_m: float | None = None,
              pitch_stop_rad: float | None = None) -> Outcome:
    """Run ``scenario`` from every row of (X0, U0) at once; return the per-row extrema.

    Between crew instants (:meth:`Scenario.instants`) every row advances with
    ``Vehicle.step_batch_track``. At each instant after the fault's onset a row ends if its
    depth is above ``surface_m`` (it has reached the surface; the model does not cover what
    follows there), below ``z_stop_m`` or its |pitch| beyond ``pitch_stop_rad`` (its outcome is
    decided; a sweep need not run it on). Ended rows leave the batch. X0, U0 are not modified.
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
    k_on = scenario.step_marks()[0]
    rows = np.arange(n)
    ks = scenario.instants()
    for k, k_next in zip(ks[:-1], ks[1:], strict=True):
        if not rows.size:
            break
        if k > k_on:
            code = _ended(vehicle, X, surface_m, z_stop_m, pitch_stop_rad)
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
                if not rows.size:
                    break
        _crew(vehicle, scenario, k, X, U)
        vehicle.step_batch_track(X, U, dt, k_next - k, k * dt, "z_m", "theta_rad", ext)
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
            record_every: int = 10, duration_s: float | None = None, **stops) -> Trajectory:
    """The recorded time history of one row of :func:`run_batch` (same start, crew actions,
    integrator calls and end conditions ``stops``), sampled every ``record_every`` steps and at
    every crew instant, up to ``duration_s`` (default: the scenario's)."""
    x0, u0 = level_start(vehicle, speed_kn, depth_m)
    X, U = x0[None, :].copy(), u0[None, :].copy()
    dt = scenario.dt_s
    k_on, _, k_end, _ = scenario.step_marks()
    if duration_s is not None:
        k_end = min(k_end, int(round(duration_s / dt)))
    ext = new_extrema(1)
    T, Xs, Us = [0.0], [X[0].copy()], [U[0].copy()]
    end = "duration"
    ks = [k for k in scenario.instants() if k < k_end] + [k_end]
    for k, k_next in zip(ks[:-1], ks[1:], strict=True):
        if k > k_on:
            code = _ended(vehicle, X, **stops)[0]
            if code >= 0:
                end = END_NAMES[code]
                break
        _crew(vehicle, scenario, k, X, U)
        Us[-1] = U[0].copy()   # the input held from this sample on
        j = k
        while j < k_next:
            m = min(k_next - j, record_every - j % record_every)
            vehicle.step_batch_track(X, U, dt, m, j * dt, "z_m", "theta_rad", ext)
            j += m
            T.append(j * dt)
            Xs.append(X[0].copy())
            Us.append(U[0].copy())
    traj = Trajectory(np.array(T), np.array(Xs), np.array(Us), vehicle.state_names,
                      vehicle.input_names, {"vehicle": vehicle.name, "dt_s": dt})
    traj.meta.update({"scenario": scenario.as_dict(), "speed_kn": float(speed_kn),
                      "depth_m": float(depth_m), "speed_mps": float(speed_kn) * KNOT,
                      "end": end})
    return traj
