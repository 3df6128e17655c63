"""Casualty scenarios for SOE sweeps: an accident and its recovery from a level trim.

A :class:`Scenario` is a fault that occurs at ``onset_s`` (inputs set then) and a recovery that
the crew applies ``delay_s`` later (more inputs set then), run for ``duration_s`` at ``dt_s``.
The casualties of the SOE (DESIGN.md "The SOE"):

- :func:`jam`: a control surface (stern planes, sail planes or rudder) runs away to an angle and
  holds it; the recovery orders the shaft (crash stop, stop or hold), the working planes (an
  order, or a planesman holding the depth, :class:`DepthHold`) and optionally an MBT
  blow. :func:`jam_dive` and :func:`jam_rise` are the stern-plane jams.
- :func:`flooding`: a hole opens in a compartment; recovery by an emergency rise (blow the MBTs,
  planes holding an up-angle, :class:`PitchHold`, ahead rpm; the crew steers the pitch with the
  blow and vent valves, :class:`BlowControl`).

The crew acts at fixed instants: the fault, the recovery and then once every ``block_s`` (a
sampled planesman, :class:`PitchHold` or :class:`DepthHold`, the blow and vent valves of
:class:`BlowControl`, and the order to stop the shaft once a crash stop has taken the headway
off). Between those instants the inputs are held and the vehicle's batch integrator advances
every row. Every crew law reads only what the firmware's sensors give (pitch and pitch rate,
depth and its rate from the depth gauge, log speed), so the firmware can fly the same procedure.

:func:`run_batch` runs one scenario for many (speed, depth) starts at once and records, per
row, the depth, pitch and heel extrema and their times. Rows never interact: a row's result
does not depend on the other rows of the batch or on how the steps are split into calls, which
is what lets the SOE builder chunk its sweep freely and still get bit-identical tables.
:func:`histories` records rows' time histories along exactly the same path.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from subeps.firmware_py.signals import KNOT_MPS
from subeps.sim.simulate import Trajectory
from subeps.sim.trim import trim_level
from subeps.sim.vehicle import Vehicle

KINDS = ("jam", "flooding")
SURFACES = ("stern_plane", "sail_plane", "rudder")
PLANES = ("stern_plane", "sail_plane")
PLANE_ORDERS = ("full_rise", "full_dive", "hold")
SHAFT_ORDERS = ("crash_stop", "stop", "hold", "ahead")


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


def depth_rate(vehicle: Vehicle, X: np.ndarray) -> np.ndarray:
    """ż (m/s, positive sinking) per row: −sinθ·u + cosθ·sinφ·v + cosθ·cosφ·w, the rate the
    depth gauge shows."""
    si = vehicle.state_index
    th, ph = X[:, si["theta_rad"]], X[:, si["phi_rad"]]
    return (-np.sin(th) * X[:, si["u_mps"]] + np.cos(th) * np.sin(ph) * X[:, si["v_mps"]]
            + np.cos(th) * np.cos(ph) * X[:, si["w_mps"]])


@dataclass(frozen=True)
class DepthHold:
    """A sampled planesman holding the depth of the recovery with the named (working) planes.

    At the recovery instant the planesman notes the depth z_rec (depth gauge). At every crew
    instant from then on the depth error and the depth rate ż (m/s, positive sinking: the rate
    of the depth gauge, :func:`depth_rate`) set a pitch target

        θ_t = clip(k_depth·(z − z_rec) + k_rate·ż, −pitch_max_rad, +pitch_max_rad)

    (bow up while deep of z_rec or sinking) and the plane order is
    δ = clip(k_theta·(θ − θ_t) + k_q·q, ±max_rad) (positive = dive), held until the next
    instant. Against a jam that drives the boat down or up this is "planes full rise" (or
    dive) until the boat levels out, then it eases the planes and brings the boat back towards
    z_rec at a small angle instead of leaving the planes hard over.
    """

    planes: tuple[str, ...]
    k_depth: float
    k_rate: float
    pitch_max_rad: float
    k_theta: float = 2.0
    k_q: float = 10.0

    def __post_init__(self):
        bad = [p for p in self.planes if p not in PLANES]
        if bad or not self.planes:
            raise ValueError(f"depth hold planes must be among {PLANES}, got "
                             f"{list(self.planes)}")
        if self.k_depth < 0.0 or self.k_rate < 0.0 or self.pitch_max_rad < 0.0:
            raise ValueError("depth hold: k_depth, k_rate and pitch_max_rad must be ≥ 0")

    def demand(self, theta: np.ndarray, q: np.ndarray, z_error: np.ndarray,
               zdot: np.ndarray) -> np.ndarray:
        """Unclipped plane order per row (rad, positive = dive)."""
        target = np.clip(self.k_depth * z_error + self.k_rate * zdot, -self.pitch_max_rad,
                         self.pitch_max_rad)
        return self.k_theta * (theta - target) + self.k_q * q

    def as_dict(self) -> dict:
        return {"planes": list(self.planes), "k_depth_rad_per_m": self.k_depth,
                "k_rate_rad_per_mps": self.k_rate, "pitch_max_rad": self.pitch_max_rad,
                "k_theta": self.k_theta, "k_q": self.k_q}


@dataclass(frozen=True)
class BlowControl:
    """The crew steering the pitch with the MBT blow and vent valves during an emergency rise.

    At every crew instant (from the recovery on) the predicted pitch θ_p = θ + lead_s·q sets
    the valves of the ``bow`` and ``stern`` MBT groups (open = 1, shut = 0), held in between:

    - bow groups: blow open while θ_p < bow_shut_rad, vent open while θ_p > bow_vent_rad;
    - stern groups: blow open while θ_p > stern_open_rad, vent open while θ_p < stern_vent_rad.

    Air forward lifts the bow and air aft the stern (each group's buoyancy ≈ 1.5 MN at ±26 m:
    ≈ 4·10⁷ N·m, the size of the Munk moment of a fast rise and of the trim moment of a
    flooded end compartment), so the boat is brought to and held in the up-angle band
    [stern_open, bow_shut] by the blow itself. The law reads only the pitch, so it is the same
    for every flooded compartment: a heavy bow keeps the pitch low, the stern group dumps air
    and the bow group blows; a heavy stern pitches the bow up, the bow group shuts and the
    stern group blows. A shut blow valve also keeps the bank's air for later in the rise, where
    it expands more.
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
class Afloat:
    """What a run that must stay afloat does once it has surfaced (first above the surface
    stop): it goes on for ``hold_s`` with the recovery's crew still at work (for the emergency
    rise: way on, the planesman's up-angle, the valves steering the pitch — the firmware's held
    state after a flooding), and the boat has stayed afloat if in that time it never sinks
    back below ``depth_m`` and meets the run's other stops. The hole stays open, so a boat
    whose reserve buoyancy or air is spent sinks or pitches over here.
    """

    hold_s: float
    depth_m: float

    def __post_init__(self):
        if self.hold_s <= 0.0 or self.depth_m <= 0.0:
            raise ValueError("afloat: hold_s and depth_m must be > 0")

    def as_dict(self) -> dict:
        return {"hold_s": self.hold_s, "depth_m": self.depth_m}


@dataclass(frozen=True)
class Scenario:
    """A casualty and its recovery as timed input changes (input names of the vehicle).

    ``fault`` inputs are set at ``onset_s``, ``recovery`` inputs at ``onset_s + delay_s``.
    From the recovery on, at every crew instant (every ``block_s``): an optional ``pitch_hold``
    or ``depth_hold`` planesman orders his planes, an optional ``blow_control`` sets the
    blow and vent valves of its MBT groups (which the recovery must blow), and the shaft is
    stopped (rpm_cmd = 0, for good) once the surge speed (log) is below
    ``stop_shaft_below_mps`` or the depth (gauge) is above ``stop_shaft_above_m``, whichever is
    set and comes first — a crash stop ends, it is not a run astern. The run lasts
    ``duration_s`` at RK4 step ``dt_s``; with ``afloat``, a row that surfaces goes on for
    ``afloat.hold_s`` and must stay afloat (the hold may run past ``duration_s``).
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
    depth_hold: DepthHold | None = None
    stop_shaft_above_m: float | None = None
    afloat: Afloat | None = None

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
        steered: list[str] = []
        for hold in (self.pitch_hold, self.depth_hold):
            if hold is None:
                continue
            both = [p for p in hold.planes if f"{p}_cmd_rad" in self.recovery or p in steered]
            if both:
                raise ValueError(f"scenario {self.name!r}: {both} ordered twice (by the "
                                 "recovery or by two planesmen)")
            steered += list(hold.planes)
        jammed = [p for p in steered if self.fault.get(f"{p}_jammed", 0.0) > 0.5]
        if jammed:
            raise ValueError(f"scenario {self.name!r}: the planesman steers the jammed "
                             f"{jammed}")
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

    def last_step(self) -> int:
        """The last step a row can reach: the duration, plus the afloat hold of a row that
        surfaces just before it."""
        k_end = self.step_marks()[2]
        if self.afloat is None:
            return k_end
        return k_end + int(round(self.afloat.hold_s / self.dt_s))

    def instants(self) -> list[int]:
        """Steps at which the crew acts (and a sweep checks for ended rows), plus the end."""
        k_on, k_rec, k_end, block = self.step_marks()
        k_last = self.last_step()
        ks = set(range(0, k_last, block)) | {k_on, k_rec, k_end, k_last}
        return sorted(k for k in ks if k <= k_last)

    def as_dict(self) -> dict:
        return {"name": self.name, "kind": self.kind, "onset_s": self.onset_s,
                "fault": dict(self.fault), "delay_s": self.delay_s,
                "recovery_s": self.recovery_s, "recovery": dict(self.recovery),
                "duration_s": self.duration_s, "dt_s": self.dt_s, "block_s": self.block_s,
                "pitch_hold": None if self.pitch_hold is None else self.pitch_hold.as_dict(),
                "depth_hold": (None if self.depth_hold is None
                                    else self.depth_hold.as_dict()),
                "stop_shaft_below_mps": self.stop_shaft_below_mps,
                "stop_shaft_above_m": self.stop_shaft_above_m,
                "blow_control": (None if self.blow_control is None
                                 else self.blow_control.as_dict()),
                "afloat": None if self.afloat is None else self.afloat.as_dict(),
                "description": self.description}


# ---------------------------------------------------------------------------------------------
# The casualties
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


def recovery_inputs(vehicle: Vehicle, *, shaft: str = "hold", ahead_rpm: float | None = None,
                    sail_planes: str = "hold", stern_planes: str = "hold",
                    blow=()) -> dict[str, float]:
    """The input changes of a recovery.

    shaft: "crash_stop" (full astern, rpm_cmd = −rpm_max; the shaft drive limits torque and
    power), "stop" (rpm_cmd = 0), "ahead" (rpm_cmd = ahead_rpm, default rpm_max) or "hold" (the
    order before the casualty). sail_planes / stern_planes: "full_rise", "full_dive" or
    "hold". blow: MBT groups whose blow valves open fully.
    """
    if shaft not in SHAFT_ORDERS:
        raise ValueError(f"shaft order must be one of {SHAFT_ORDERS}, got {shaft!r}")
    if ahead_rpm is not None and shaft != "ahead":
        raise ValueError("ahead_rpm goes with shaft = 'ahead'")
    rpm_max = vehicle.values["shaft"]["rpm_max"]
    rec: dict[str, float] = {}
    if shaft == "crash_stop":
        rec["rpm_cmd"] = -rpm_max
    elif shaft == "stop":
        rec["rpm_cmd"] = 0.0
    elif shaft == "ahead":
        rec["rpm_cmd"] = float(rpm_max if ahead_rpm is None else ahead_rpm)
    rec.update(_plane_cmd(vehicle, "sail_plane", sail_planes))
    rec.update(_plane_cmd(vehicle, "stern_plane", stern_planes))
    rec.update(_blow(vehicle, blow))
    return rec


def describe_recovery(rec: dict[str, float]) -> str:
    parts = []
    if "rpm_cmd" in rec:
        r = rec["rpm_cmd"]
        parts.append("crash stop" if r < 0 else "stop the shaft" if r == 0 else f"ahead {r:g} rpm")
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
            blow_control: BlowControl | None = None,
            depth_hold: DepthHold | None = None,
            stop_shaft_above_m: float | None = None, afloat: Afloat | None = None) -> Scenario:
    if pitch_hold is not None:
        for p in pitch_hold.planes:
            rec.pop(f"{p}_cmd_rad", None)
        text += (f"; planes steered to hold {np.degrees(pitch_hold.pitch_rad):+.0f}° pitch ("
                 + ", ".join(p.replace("_", " ") + "s" for p in pitch_hold.planes) + ")")
    if depth_hold is not None:
        d = depth_hold
        for p in d.planes:
            rec.pop(f"{p}_cmd_rad", None)
        text += ("; " + " and ".join(p.replace("_", " ") + "s" for p in d.planes)
                 + f" hold the depth (pitch target {np.degrees(d.k_depth):g}°/m of depth error"
                 f" + {np.degrees(d.k_rate):g}° per m/s of depth rate, within "
                 f"±{np.degrees(d.pitch_max_rad):g}°)")
    if stop_shaft_below_mps is not None:
        text += f"; shaft stopped once u < {stop_shaft_below_mps:.3g} m/s"
    if stop_shaft_above_m is not None:
        text += f"; shaft stopped once above {stop_shaft_above_m:g} m"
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
                 blow_control, depth_hold,
                 None if stop_shaft_above_m is None else float(stop_shaft_above_m), afloat)
    if afloat is not None:
        text += (f"; once surfaced it goes on {afloat.hold_s:g} s and must stay afloat (not "
                 f"back below {afloat.depth_m:g} m)")
    unknown = sorted(k for k in [*s.fault, *s.recovery, *valves] if k not in vehicle.input_index)
    if unknown:
        raise KeyError(f"{vehicle.name}: scenario {name!r} sets unknown input(s) {unknown}; "
                       f"inputs are {', '.join(vehicle.input_names)}")
    return s


def _surface_words(surface: str, jam_rad: float) -> str:
    if surface == "rudder":
        return f"rudder jams {np.degrees(abs(jam_rad)):.1f}° hard over"
    way = "dive" if jam_rad > 0 else "rise"
    return f"{surface.replace('_', ' ')}s jam at {np.degrees(abs(jam_rad)):.1f}° {way}"


def jam(vehicle: Vehicle, surface: str, jam_rad: float, delay_s: float, *,
        shaft: str = "crash_stop", ahead_rpm: float | None = None, sail_planes: str = "hold",
        stern_planes: str = "hold", blow=(), name: str | None = None, **run) -> Scenario:
    """``surface`` (stern_plane, sail_plane or rudder) runs away to ``jam_rad`` (planes:
    positive = dive; rudder: its own sign) and holds it; after ``delay_s`` the recovery: the
    ``shaft`` order (see :func:`recovery_inputs`), the plane orders, blow the ``blow`` MBT groups.

    ``run``: onset_s, duration_s, dt_s, block_s, pitch_hold, depth_hold,
    stop_shaft_below_mps, stop_shaft_above_m, blow_control (see :class:`Scenario`).
    """
    if surface not in SURFACES:
        raise ValueError(f"jam surface must be one of {SURFACES}, got {surface!r}")
    fault = {f"{surface}_jammed": 1.0, f"{surface}_jam_rad": float(jam_rad)}
    rec = recovery_inputs(vehicle, shaft=shaft, ahead_rpm=ahead_rpm, sail_planes=sail_planes,
                          stern_planes=stern_planes, blow=blow)
    ordered = [p for p in PLANES if p == surface and f"{p}_cmd_rad" in rec]
    if ordered:
        raise ValueError(f"the recovery orders the jammed {surface}")
    text = f"{_surface_words(surface, jam_rad)}; after {delay_s:g} s: {describe_recovery(rec)}"
    if name is None:
        name = f"{surface}_jam"
    return _finish(vehicle, name, "jam", fault, delay_s, rec, text, **run)


def jam_dive(vehicle: Vehicle, jam_rad: float, delay_s: float, *, crash_stop: bool = True,
             sail_planes: str = "full_rise", blow=("fwd", "aft"), name: str = "jam_dive",
             **run) -> Scenario:
    """Stern planes jam at ``+|jam_rad|`` (dive); after ``delay_s`` the recovery: crash stop (or
    not), sail planes ``sail_planes``, blow the ``blow`` MBT groups."""
    return jam(vehicle, "stern_plane", abs(float(jam_rad)), delay_s,
               shaft="crash_stop" if crash_stop else "hold", sail_planes=sail_planes,
               blow=blow, name=name, **run)


def jam_rise(vehicle: Vehicle, jam_rad: float, delay_s: float, *, crash_stop: bool = True,
             sail_planes: str = "full_dive", blow=(), name: str = "jam_rise",
             **run) -> Scenario:
    """Stern planes jam at ``−|jam_rad|`` (rise); after ``delay_s`` the recovery: crash stop (or
    not), sail planes ``sail_planes``, blow the ``blow`` MBT groups (none by default)."""
    return jam(vehicle, "stern_plane", -abs(float(jam_rad)), delay_s,
               shaft="crash_stop" if crash_stop else "hold", sail_planes=sail_planes,
               blow=blow, name=name, **run)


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
    fault = {f"hole_area_m2_{compartment}": float(hole_area_m2)}
    rec = recovery_inputs(vehicle, shaft="ahead", ahead_rpm=ahead_rpm, sail_planes=planes,
                          stern_planes=planes, blow=blow)
    text = (f"{hole_area_m2:g} m² hole in the {compartment} compartment; after {delay_s:g} s: "
            f"{describe_recovery(rec)}")
    return _finish(vehicle, name, "flooding", fault, delay_s, rec, text, **run)


# ---------------------------------------------------------------------------------------------
# Level starts
# ---------------------------------------------------------------------------------------------

_TRIMS: dict[tuple[str, float], tuple[np.ndarray, np.ndarray]] = {}
_TRIMS_MAX = 4096


def vehicle_key(vehicle: Vehicle) -> str:
    """A digest of the vehicle's model parameters: the vehicle file's sha256 does not tell a
    perturbed copy of the model (robust SOE samples) from the file's own."""
    key = getattr(vehicle, "_casualty_key", None)
    if key is None:
        h = hashlib.sha256(vehicle.sha256.encode())
        coeffs, *arrays = vehicle.params
        h.update(np.asarray(tuple(coeffs), dtype=np.float64).tobytes())
        for a in arrays:
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        key = h.hexdigest()
        vehicle._casualty_key = key
    return key


def level_start(vehicle: Vehicle, speed_kn: float, depth_m: float) -> tuple[np.ndarray, np.ndarray]:
    """State and input of a level trim at ``speed_kn`` and ``depth_m``.

    The trim is solved once per speed at 100 m (deep enough that the hull is fully submerged;
    deeper the hydrostatics do not depend on depth) and the depth is then set, so every start
    at one speed shares the same trimmed rpm and plane angles whichever depth or process asks.
    """
    key = (vehicle_key(vehicle), float(speed_kn))
    if key not in _TRIMS:
        if len(_TRIMS) >= _TRIMS_MAX:
            _TRIMS.clear()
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
END_DURATION, END_SURFACE, END_DEPTH, END_PITCH, END_HEEL, END_AFLOAT, END_SANK = range(7)
END_NAMES = ("duration", "surface", "depth", "pitch", "heel", "afloat", "sank")


@dataclass
class Outcome:
    """Per-row results of a batch run (arrays of shape (N,), SI units, depth positive down).

    z_max_m / t_z_max_s: deepest depth and when; z_min_m / t_z_min_s: shallowest depth and
    when; theta_max_rad / theta_min_rad: most nose-up / nose-down pitch; phi_max_rad /
    phi_min_rad: most starboard / port heel; all from t = 0 to the end of the row's run. end:
    why the run ended (END_NAMES: the full duration, reached the surface threshold, passed the
    stop depth, the stop pitch or the stop heel; with an afloat hold, stayed afloat through it
    or sank back) and t_end_s when. z_end_m, u_end_mps: depth
    and surge speed at the end; zdot_end_mps: depth rate at the end. t_surface_s: when a run
    with an afloat hold first surfaced (NaN: never). recovery_s: when the recovery began.
    """

    z_max_m: np.ndarray
    t_z_max_s: np.ndarray
    z_min_m: np.ndarray
    t_z_min_s: np.ndarray
    theta_max_rad: np.ndarray
    theta_min_rad: np.ndarray
    phi_max_rad: np.ndarray
    phi_min_rad: np.ndarray
    z_end_m: np.ndarray
    u_end_mps: np.ndarray
    zdot_end_mps: np.ndarray
    end: np.ndarray
    t_end_s: np.ndarray
    t_surface_s: np.ndarray
    recovery_s: float
    meta: dict = field(default_factory=dict)

    FIELDS = ("z_max_m", "t_z_max_s", "z_min_m", "t_z_min_s", "theta_max_rad", "theta_min_rad",
              "phi_max_rad", "phi_min_rad", "z_end_m", "u_end_mps", "zdot_end_mps", "end",
              "t_end_s", "t_surface_s")

    @property
    def pitch_peak_rad(self) -> np.ndarray:
        """Largest |θ| during the run."""
        return np.maximum(np.abs(self.theta_max_rad), np.abs(self.theta_min_rad))

    @property
    def heel_peak_rad(self) -> np.ndarray:
        """Largest |φ| during the run."""
        return np.maximum(np.abs(self.phi_max_rad), np.abs(self.phi_min_rad))

    def row(self, i: int) -> dict:
        d = {k: float(getattr(self, k)[i]) for k in self.FIELDS if k != "end"}
        d["end"] = END_NAMES[int(self.end[i])]
        return d


def apply_inputs(vehicle: Vehicle, U: np.ndarray, inputs: dict[str, float]) -> None:
    """Set the named inputs in every row of U."""
    iu = vehicle.input_index
    for k, v in inputs.items():
        U[:, iu[k]] = v


def _crew(vehicle: Vehicle, s: Scenario, k: int, X: np.ndarray, U: np.ndarray,
          memory: dict[str, np.ndarray], marks: tuple[int, int, int, int] | None = None) -> None:
    """What the crew does at step k (a crew instant) to every row; ``memory`` holds per-row
    values the crew noted earlier (the depth at the recovery); ``marks``: s.step_marks()."""
    k_on, k_rec, _, _ = s.step_marks() if marks is None else marks
    si, ui = vehicle.state_index, vehicle.input_index
    if k == k_on:
        apply_inputs(vehicle, U, s.fault)
    if k == k_rec:
        apply_inputs(vehicle, U, s.recovery)
        memory["z_rec_m"] = X[:, si["z_m"]].copy()
    if k < k_rec:
        return
    theta, q = X[:, si["theta_rad"]], X[:, si["q_radps"]]
    hold = s.pitch_hold
    if hold is not None:
        demand = hold.k_theta * (theta - hold.pitch_rad) + hold.k_q * q
        for plane in hold.planes:
            U[:, ui[f"{plane}_cmd_rad"]] = np.clip(demand, -vehicle.values[plane]["max_rad"],
                                                       vehicle.values[plane]["max_rad"])
    drh = s.depth_hold
    if drh is not None:
        demand = drh.demand(theta, q, X[:, si["z_m"]] - memory["z_rec_m"],
                            depth_rate(vehicle, X))
        for plane in drh.planes:
            U[:, ui[f"{plane}_cmd_rad"]] = np.clip(demand, -vehicle.values[plane]["max_rad"],
                                                       vehicle.values[plane]["max_rad"])
    if s.stop_shaft_below_mps is not None:
        U[X[:, si["u_mps"]] < s.stop_shaft_below_mps, ui["rpm_cmd"]] = 0.0
    if s.stop_shaft_above_m is not None:
        U[X[:, si["z_m"]] < s.stop_shaft_above_m, ui["rpm_cmd"]] = 0.0
    if s.blow_control is not None:
        valves = s.blow_control.valves(theta, q)
        for name, opening in valves.items():
            U[:, ui[name]] = opening


def _ended(vehicle: Vehicle, X: np.ndarray, surface_m=None, z_stop_m=None,
           pitch_stop_rad=None, heel_stop_rad=None) -> np.ndarray | None:
    """Per row: −1 (runs on) or the END_* code of why it ends now; None if no row ends."""
    si = vehicle.state_index
    z = X[:, si["z_m"]]
    tests = []
    if surface_m is not None:
        tests.append((END_SURFACE, z < surface_m))
    if pitch_stop_rad is not None:
        tests.append((END_PITCH, np.abs(X[:, si["theta_rad"]]) > pitch_stop_rad))
    if heel_stop_rad is not None:
        tests.append((END_HEEL, np.abs(X[:, si["phi_rad"]]) > heel_stop_rad))
    if z_stop_m is not None:
        tests.append((END_DEPTH, z > z_stop_m))
    if not any(hit.any() for _, hit in tests):
        return None
    code = np.full(X.shape[0], -1, dtype=np.int64)
    for end, hit in tests:          # the first test that holds names the end
        code[(code < 0) & hit] = end
    return code


def _ended_afloat(vehicle: Vehicle, X: np.ndarray, stops: dict, memory: dict[str, np.ndarray],
                  k: int, k_end: int, hold_k: int, fl: Afloat) -> np.ndarray | None:
    """:func:`_ended` for a run with an afloat hold: surfacing starts the hold instead of
    ending the row (the crew goes on); a held row ends once it sinks back below ``fl.depth_m``
    (END_SANK) or has been held ``hold_k`` steps (END_AFLOAT); a row not surfaced by ``k_end``
    ends there."""
    z = X[:, vehicle.state_index["z_m"]]
    code = _ended(vehicle, X, **dict(stops, surface_m=None))
    if code is None:
        code = np.full(X.shape[0], -1, dtype=np.int64)
    k_surf = memory["k_surf"]
    if stops.get("surface_m") is not None:
        k_surf[(k_surf < 0) & (code < 0) & (z < stops["surface_m"])] = k
    up = k_surf >= 0
    code[(code < 0) & up & (z > fl.depth_m)] = END_SANK
    code[(code < 0) & up & (k - k_surf >= hold_k)] = END_AFLOAT
    code[(code < 0) & ~up & (k >= k_end)] = END_DURATION
    return code if (code >= 0).any() else None


def _simulate(vehicle: Vehicle, scenario: Scenario, X0: np.ndarray, U0: np.ndarray,
              stops: dict, record_every: int | None = None, k_stop: int | None = None):
    """The one path every batch run takes; returns (Outcome, records or None).

    Between crew instants every row advances with the integrator's tracking batch stepper
    (depth, pitch and heel extrema after every step). At each instant after the fault's onset
    rows meeting a stop condition end and leave the batch (with ``scenario.afloat`` a row
    that surfaces goes on first: :func:`_ended_afloat`). With ``record_every`` the rows'
    states and inputs are kept every ``record_every`` steps and at every crew instant.
    """
    X = np.ascontiguousarray(X0, dtype=np.float64).copy()
    U = np.ascontiguousarray(U0, dtype=np.float64).copy()
    if X.ndim != 2 or X.shape[1] != vehicle.n_state or U.shape != (X.shape[0], vehicle.n_input):
        raise ValueError(f"{vehicle.name}: X0 must be (N, {vehicle.n_state}) and U0 "
                         f"(N, {vehicle.n_input}); got {X.shape} and {U.shape}")
    n = X.shape[0]
    si = vehicle.state_index
    iz, ith, iph = si["z_m"], si["theta_rad"], si["phi_rad"]
    track = vehicle.integrator.batch_track
    tracked = np.array([iz, ith, iph], dtype=np.int64)
    ext = np.empty((n, 8))
    ext[:, 0] = ext[:, 2] = X[:, iz]
    ext[:, 1] = ext[:, 3] = 0.0
    ext[:, 4] = ext[:, 5] = X[:, ith]
    ext[:, 6] = ext[:, 7] = X[:, iph]
    dt = scenario.dt_s
    marks = scenario.step_marks()
    k_on, _, k_end, _ = marks
    fl = scenario.afloat
    k_last = scenario.last_step()
    hold_k = k_last - k_end
    if k_stop is not None:
        k_end, k_last = min(k_end, k_stop), min(k_last, k_stop)
    end = np.full(n, END_DURATION, dtype=np.int64)
    t_end = np.full(n, k_last * dt)
    t_surf = np.full(n, np.nan)
    X_out, ext_out = X.copy(), ext.copy()
    rows = np.arange(n)
    memory: dict[str, np.ndarray] = {}
    if fl is not None:
        memory["k_surf"] = np.full(n, -1, dtype=np.int64)
    rec = None
    if record_every is not None:
        rec = {"t": [[0.0] for _ in range(n)], "x": [[X[i].copy()] for i in range(n)],
               "u": [[U[i].copy()] for i in range(n)]}
    ks = [k for k in scenario.instants() if k < k_last] + [k_last]
    for k, k_next in zip(ks[:-1], ks[1:], strict=True):
        if not rows.size:
            break
        if k <= k_on:
            code = None
        elif fl is None:
            code = _ended(vehicle, X, **stops)
        else:
            code = _ended_afloat(vehicle, X, stops, memory, k, k_end, hold_k, fl)
        if code is not None:
            done = code >= 0
            if done.any():
                ids = rows[done]
                end[ids] = code[done]
                t_end[ids] = k * dt
                if fl is not None:
                    ksd = memory["k_surf"][done]
                    t_surf[ids] = np.where(ksd >= 0, ksd * dt, np.nan)
                X_out[ids] = X[done]
                ext_out[ids] = ext[done]
                keep = ~done
                rows = rows[keep]
                X = np.ascontiguousarray(X[keep])
                U = np.ascontiguousarray(U[keep])
                ext = np.ascontiguousarray(ext[keep])
                for key in memory:
                    memory[key] = memory[key][keep]
                if not rows.size:
                    break
        _crew(vehicle, scenario, k, X, U, memory, marks)
        if rec is None:
            track(X, U, vehicle.params, dt, k_next - k, k * dt, tracked, ext)
            continue
        for j, i in enumerate(rows):           # the input held from this sample on
            rec["u"][i][-1] = U[j].copy()
        j = k
        while j < k_next:
            m = min(k_next - j, record_every - j % record_every)
            track(X, U, vehicle.params, dt, m, j * dt, tracked, ext)
            j += m
            for r, i in enumerate(rows):
                rec["t"][i].append(j * dt)
                rec["x"][i].append(X[r].copy())
                rec["u"][i].append(U[r].copy())
    if fl is not None and rows.size:          # the last instant decides the rows held to it
        code = _ended_afloat(vehicle, X, stops, memory, k_last, k_end, hold_k, fl)
        if code is not None:
            end[rows[code >= 0]] = code[code >= 0]
        t_surf[rows] = np.where(memory["k_surf"] >= 0, memory["k_surf"] * dt, np.nan)
    X_out[rows] = X
    ext_out[rows] = ext
    zdot = depth_rate(vehicle, X_out)
    out = Outcome(z_max_m=ext_out[:, 0], t_z_max_s=ext_out[:, 1],
                  z_min_m=ext_out[:, 2], t_z_min_s=ext_out[:, 3],
                  theta_max_rad=ext_out[:, 4], theta_min_rad=ext_out[:, 5],
                  phi_max_rad=ext_out[:, 6], phi_min_rad=ext_out[:, 7],
                  z_end_m=X_out[:, iz], u_end_mps=X_out[:, si["u_mps"]], zdot_end_mps=zdot,
                  end=end, t_end_s=t_end, t_surface_s=t_surf, recovery_s=scenario.recovery_s,
                  meta={"scenario": scenario.name, "kind": scenario.kind})
    return out, rec


def run_batch(vehicle: Vehicle, scenario: Scenario, X0: np.ndarray, U0: np.ndarray, *,
              surface_m: float | None = None, z_stop_m: float | None = None,
              pitch_stop_rad: float | None = None,
              heel_stop_rad: float | None = None) -> Outcome:
    """Run ``scenario`` from every row of (X0, U0) at once; return the per-row extrema.

    Between crew instants (:meth:`Scenario.instants`) every row advances with the vehicle's
    tracking batch integrator. At each instant after the fault's onset a row ends if its
    depth is above ``surface_m`` (it has reached the surface; the model does not cover what
    follows there), below ``z_stop_m`` or its |pitch| or |heel| beyond ``pitch_stop_rad`` /
    ``heel_stop_rad`` (its outcome is decided; a sweep need not run it on). Ended rows leave
    the batch. X0, U0 are not modified.
    """
    stops = {"surface_m": surface_m, "z_stop_m": z_stop_m, "pitch_stop_rad": pitch_stop_rad,
             "heel_stop_rad": heel_stop_rad}
    return _simulate(vehicle, scenario, X0, U0, stops)[0]


def run(vehicle: Vehicle, scenario: Scenario, speeds_kn, depths_m, **stops) -> Outcome:
    """Trim level at each (speed, depth) pair and run ``scenario`` from all of them at once."""
    X, U = level_starts(vehicle, speeds_kn, depths_m)
    return run_batch(vehicle, scenario, X, U, **stops)


def histories(vehicle: Vehicle, scenario: Scenario, speeds_kn, depths_m, record_every: int = 10,
              duration_s: float | None = None, **stops) -> list[Trajectory]:
    """The recorded time histories of rows of :func:`run` (same starts, crew actions,
    integrator steps and end conditions ``stops``), all in one batch, sampled every
    ``record_every`` steps and at every crew instant, up to ``duration_s`` (default: the
    scenario's). Each row's last sample is where its run ended."""
    speeds, depths = np.broadcast_arrays(np.asarray(speeds_kn, dtype=float).ravel(),
                                         np.asarray(depths_m, dtype=float).ravel())
    X, U = level_starts(vehicle, speeds, depths)
    full = {"surface_m": None, "z_stop_m": None, "pitch_stop_rad": None, "heel_stop_rad": None}
    full.update(stops)
    k_stop = None if duration_s is None else int(round(duration_s / scenario.dt_s))
    out, rec = _simulate(vehicle, scenario, X, U, full, int(record_every), k_stop)
    trajs = []
    dt = scenario.dt_s
    for i in range(speeds.size):
        traj = Trajectory(np.array(rec["t"][i]), np.array(rec["x"][i]), np.array(rec["u"][i]),
                          vehicle.state_names, vehicle.input_names,
                          {"vehicle": vehicle.name, "dt_s": dt})
        traj.meta.update({"scenario": scenario.as_dict(), "speed_kn": float(speeds[i]),
                          "depth_m": float(depths[i]), "speed_mps": float(speeds[i]) * KNOT_MPS,
                          "end": END_NAMES[int(out.end[i])]})
        trajs.append(traj)
    return trajs


def history(vehicle: Vehicle, scenario: Scenario, speed_kn: float, depth_m: float,
            record_every: int = 10, duration_s: float | None = None, **stops) -> Trajectory:
    """The recorded time history of one row of :func:`run_batch` (:func:`histories`)."""
    return histories(vehicle, scenario, [speed_kn], [depth_m], record_every, duration_s,
                     **stops)[0]
