"""The plant of a scenario: the 6-DOF boat, its sensor suite and the scenario's faults, no I/O.

One :class:`Plant` serves both paths: the plant process (:mod:`subeps.hil.plant_process`)
calls :meth:`sensor_frame`, :meth:`command` and :meth:`step` once per lockstep step around its
link, and the in-process runner (:mod:`subeps.hil.loop`) advances the same arrays with the same
compiled functions (the sensor suite's ``measure``, the vehicle's RK4 step) in a compiled loop
between the scenario's events. So both give the same trajectory for the same frames.

Time of step k: ``time_usec(k)·1e-6`` (the frames' ``time_usec``), the firmware's clock too.

Faults: jams and flooding start at their time and persist; sensor faults (dropout, bias,
stuck, noise) and link losses last their duration. Stale commands (no actuator frame for a
step, or during a link loss): the last command is held for up to :data:`STALE_HOLD_S`; after
that the planes and rudder go to zero while shaft rpm and valve commands keep their last value
(a blow in progress goes on). During a link loss no sensor content reaches the firmware: the
plant keeps stamping frames but clears every validity bit (values NaN).
"""

from __future__ import annotations

import math

import numpy as np

from subeps.firmware_py.signals import COMMAND
from subeps.hil.icd.messages import ActuatorFrame, SensorFrame, SensorValid
from subeps.hil.scenario import SENSOR_FAULTS, TIME_TOL_S, Scenario

STALE_HOLD_S = 0.5
"""How long the plant's actuators hold the last command without a fresh one (s): a stand-in
for the actuator electronics' watchdog, 10 ticks at 20 Hz (a lost frame or two is ridden
through, a lost link zeroes the surfaces within half a second)."""
CMD_NAMES = COMMAND.names
"""The actuator frame's commands, in the order of ``last_cmd``."""
N_SURFACES = 3          # the first three commands are the control surfaces


def truth_dtype(vehicle) -> np.dtype:
    """Row layout of the plant's truth log: ``t_s``, every state, every input as applied, the
    true ballast gauges (``sim.sensors.GAUGES``) and ``stale`` (1.0 where no actuator command
    reached the plant); all float64."""
    from subeps.sim.sensors import GAUGES

    return np.dtype([("t_s", "f8"), *[(n, "f8") for n in vehicle.state_names],
                     *[(n, "f8") for n in vehicle.input_names], *[(n, "f8") for n in GAUGES],
                     ("stale", "f8")])


def time_usec(k: int, rate_hz: float) -> int:
    """The frame timestamp of step k [µs]."""
    return int(round(k * 1e6 / rate_hz))


class Plant:
    """Boat + sensor suite + faults for one scenario."""

    def __init__(self, sc: Scenario) -> None:
        from subeps.sim.sensors import CHANNELS, SensorFault, SensorSuite
        from subeps.sim.trim import trim_level
        from subeps.sim.vehicle import load_vehicle

        self.sc = sc
        self.v = load_vehicle(sc.vehicle)
        trim = trim_level(self.v, sc.speed_kn, sc.depth_m)
        self.x = trim.x.copy()
        self.u = trim.u.copy()
        si, self.ii = self.v.state_index, self.v.input_index
        self.x[si["psi_rad"]] = math.radians(sc.heading_deg)
        self.si = si
        sensor_faults = [SensorFault(f.channel, SENSOR_FAULTS[f.kind], f.t_s, f.duration_s,
                                     0.0 if math.isnan(f.value) else f.value)
                         for f in sc.faults if f.kind in SENSOR_FAULTS]
        self.sensors = SensorSuite(self.v, seed=sc.seed, faults=sensor_faults)
        self.channels = CHANNELS
        self.dt = sc.dt
        self.cmd_index = np.array([self.ii[n] for n in CMD_NAMES], dtype=np.int64)
        self.last_cmd = self.u[self.cmd_index].copy()
        self.last_cmd_t = np.zeros(1)             # array: the compiled runner updates it
        self.last_mode = 2
        self.last_fs = 0
        self.stale_steps = 0
        self.lost_frames = 0
        self._applied: set[int] = set()
        self._row: np.ndarray | None = None
        groups = {n: int(g) for g, names in _groups().items() for n in names}
        self.group_bit = np.array([groups[c] for c in CHANNELS], dtype=np.int64)
        self.v.step(self.x.copy(), self.u.copy(), self.dt, 1)   # JIT warm-up before step 0

    # ---- time and events ----------------------------------------------------------------
    def time_s(self, k: int) -> float:
        return time_usec(k, self.sc.rate_hz) * 1e-6

    def event_steps(self) -> list[int]:
        """Steps at which a fault starts or ends or a link loss begins or ends."""
        ts = set(self.sensors.change_times())
        for f in self.sc.faults:
            ts.add(f.t_s)
            if f.kind == "link_loss" and math.isfinite(f.duration_s):
                ts.add(f.t_s + f.duration_s)
        return sorted({self.first_step_at(t) for t in ts})

    def first_step_at(self, t: float) -> int:
        """The first step whose time is at or after t (within 1e-9 s)."""
        k = max(0, int(math.floor(t * self.sc.rate_hz)) - 1)
        while self.time_s(k) < t - TIME_TOL_S:
            k += 1
        return k

    def link_lost(self, t: float) -> bool:
        return any(f.kind == "link_loss" and f.active(t) for f in self.sc.faults)

    def apply_faults(self, t: float) -> None:
        """Jams and flooding start at their time and persist; sensor faults as at time t."""
        for i, f in enumerate(self.sc.faults):
            if i in self._applied or t < f.t_s - TIME_TOL_S:
                continue
            self._applied.add(i)
            if f.kind.endswith("_jam"):
                surface = f.kind[: -len("_jam")]
                self.u[self.ii[f"{surface}_jammed"]] = 1.0
                self.u[self.ii[f"{surface}_jam_rad"]] = math.radians(f.angle_deg)
            elif f.kind == "flooding":
                self.u[self.ii[f"hole_area_m2_{f.compartment}"]] = f.hole_area_m2
        self.sensors.apply_faults(t)

    # ---- one lockstep step over a link ----------------------------------------------------
    def sensor_frame(self, k: int) -> SensorFrame:
        """Measure step k and pack it as sensor frame k (a lost link: validity cleared)."""
        r = self.sensors.measure(k, self.x)
        tu = time_usec(k, self.sc.rate_hz)
        if self.link_lost(self.time_s(k)):
            self.lost_frames += 1
            return SensorFrame(seq=k, time_usec=tu, valid_flags=0)
        valid = int(SensorValid.ALL)
        vals = r.values
        for c in range(len(self.channels)):
            if not r.valid[c] or not math.isfinite(vals[c]):
                valid &= ~int(self.group_bit[c])
        return SensorFrame(seq=k, time_usec=tu, valid_flags=valid,
                           **{n: float(vals[c]) for c, n in enumerate(self.channels)})

    def command(self, k: int, act: ActuatorFrame | None) -> bool:
        """Apply the actuator frame for step k (None: stale). Returns True when stale."""
        t = self.time_s(k)
        if act is not None and not self.link_lost(t):
            self.last_cmd[:] = [getattr(act, n) for n in CMD_NAMES]
            self.last_cmd_t[0] = t
            self.last_mode, self.last_fs = act.control_mode, act.failsafe_flags
            stale = False
        else:
            stale = True
            self.stale_steps += 1
            if t - self.last_cmd_t[0] > STALE_HOLD_S:
                self.last_cmd[:N_SURFACES] = 0.0
        self.u[self.cmd_index] = self.last_cmd
        return stale

    def truth_row(self, k: int, stale: bool) -> np.ndarray:
        """The truth row of step k (after its command, before its integration)."""
        row = np.empty(1, dtype=truth_dtype(self.v)) if self._row is None else self._row
        self._row = row
        flat = row.view(np.float64)
        ns, ni = self.v.n_state, self.v.n_input
        flat[0] = self.time_s(k)
        flat[1:1 + ns] = self.x
        flat[1 + ns:1 + ns + ni] = self.u
        flat[1 + ns + ni:-1] = self.sensors.gauges
        flat[-1] = 1.0 if stale else 0.0
        return row

    def step(self) -> None:
        self.v.step_inplace(self.x, self.u, self.dt, 1)
        if not np.all(np.isfinite(self.x)):
            raise FloatingPointError("plant state is not finite")



def _groups() -> dict:
    from subeps.hil.icd.messages import SENSOR_GROUPS

    return SENSOR_GROUPS
