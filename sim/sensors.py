"""The boat's sensor suite: what its instruments report about the true state.

Depth from a pressure gauge (sea pressure inverted with the nominal ρ and g), attitude and body
rates from an INS, surge speed through water from an EM log, the sway and heave velocities from
the INS/DVL, control-surface positions from their feedback transducers, shaft speed from a
tachometer, the MBT groups' water fill and the HP-air pressure from their gauges. Each channel
adds seeded Gaussian noise (σ from the vehicle file's ``[sensors]``) and can drop out, stick,
carry a bias or extra noise (:class:`SensorFault`).

The noise of channel c at step k is a pure function of (seed, k, c): a counter-based generator
(SplitMix64 hashing, Box–Muller), so the readings do not depend on how the steps are grouped
into calls, and the in-process runner and the plant process (which call the same compiled
:func:`measure`) read the same values bit for bit.

``CHANNELS`` are the sensor vector's fields in the ICD's order (``subeps.firmware_py.signals``
``SENSOR``; a test checks the two agree).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from subeps.sim.physics.ballast import bank_state, tank_air_volume
from subeps.sim.physics.saturation import clip

CHANNELS = ("depth_m", "roll_rad", "pitch_rad", "yaw_rad", "p_radps", "q_radps", "r_radps",
            "speed_mps", "stern_plane_rad", "sail_plane_rad", "rudder_rad", "shaft_rpm",
            "mbt_fwd_water_frac", "mbt_aft_water_frac", "hp_air_bar", "v_mps", "w_mps")
N_CHANNELS = len(CHANNELS)
FAULT_KINDS = ("dropout", "stuck", "bias", "noise")
PA_PER_BAR = 1e5
GAUGES = ("mbt_fwd_water_frac", "mbt_aft_water_frac", "hp_air_bar")
"""The true values of the ballast gauges (before any sensor fault), for the truth log."""

# channel → true state it reads (the ballast gauges are computed from the tank states)
_SOURCE = {"depth_m": "z_m", "roll_rad": "phi_rad", "pitch_rad": "theta_rad",
           "yaw_rad": "psi_rad", "p_radps": "p_radps", "q_radps": "q_radps", "r_radps": "r_radps",
           "speed_mps": "u_mps", "stern_plane_rad": "stern_plane_rad",
           "sail_plane_rad": "sail_plane_rad", "rudder_rad": "rudder_rad",
           "shaft_rpm": "shaft_rpm", "v_mps": "v_mps", "w_mps": "w_mps"}
_NOISE_KEY = {"depth_m": "depth_noise_m", "roll_rad": "attitude_noise_rad",
              "pitch_rad": "attitude_noise_rad", "yaw_rad": "attitude_noise_rad",
              "p_radps": "rate_noise_radps", "q_radps": "rate_noise_radps",
              "r_radps": "rate_noise_radps", "speed_mps": "speed_noise_mps",
              "stern_plane_rad": "actuator_noise_rad", "sail_plane_rad": "actuator_noise_rad",
              "rudder_rad": "actuator_noise_rad", "shaft_rpm": "rpm_noise",
              "v_mps": "dvl_noise_mps", "w_mps": "dvl_noise_mps"}
I_MBT_FWD = CHANNELS.index("mbt_fwd_water_frac")
I_MBT_AFT = CHANNELS.index("mbt_aft_water_frac")
I_HP_AIR = CHANNELS.index("hp_air_bar")
I_YAW = CHANNELS.index("yaw_rad")

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_KSTEP = np.uint64(0xD1B54A32D192ED03)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TO_UNIT = 1.0 / 9007199254740992.0      # 2⁻⁵³


@nb.njit(cache=True, inline="always")
def _mix(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@nb.njit(cache=True)
def gauss(seed, k, stream):
    """Standard normal number of (seed, step k, stream): counter-based, order-free."""
    base = _mix(np.uint64(seed) * _GOLDEN + np.uint64(k) * _KSTEP + np.uint64(stream))
    a = _mix(base + _GOLDEN)
    b = _mix(base + _GOLDEN + _GOLDEN)
    u1 = (float(a >> _S11) + 1.0) * _TO_UNIT          # (0, 1]
    u2 = float(b >> _S11) * _TO_UNIT                  # [0, 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@nb.njit(cache=True, nogil=True)
def measure(x, k, seed, src, sigma, bias, extra, stuck, dropout, last, tanks, air0, env, out,
            valid, gauges):
    """Sample every channel at step k from the true state x into ``out`` (``valid`` 0 where a
    channel dropped out); ``gauges`` gets the true forward and aft MBT water fill and HP-air
    pressure. ``env`` = (ρ, g, p_atm, T_sea); ``tanks`` the model's MBT table, ``air0`` the
    state index of the first group's bank air (bank, tank air per group)."""
    n = out.shape[0]
    for c in range(n):
        s = src[c]
        if s >= 0:
            out[c] = x[s] + sigma[c] * gauss(seed, k, c)
    out[I_YAW] = (out[I_YAW] + math.pi) % (2.0 * math.pi) - math.pi
    # ballast gauges: water fill of the first and last MBT group, the lower HP bank
    z, phi, th = x[8], x[9], x[10]
    sth, cc = math.sin(th), math.cos(th) * math.cos(phi)
    n_t = tanks.shape[0]
    hp = math.inf
    for t in range(n_t):
        m_bank, m_air = x[air0 + 2 * t], x[air0 + 2 * t + 1]
        v_air, _, _ = tank_air_volume(m_air, env[3], tanks[t, 3], tanks[t, 2], tanks[t, 0],
                                      tanks[t, 1], z, sth, cc, env[0], env[1], env[2])
        frac = clip((tanks[t, 3] - v_air) / tanks[t, 3], 0.0, 1.0)
        if t == 0:
            out[I_MBT_FWD] = frac
        if t == n_t - 1:
            out[I_MBT_AFT] = frac
        p_b, _ = bank_state(m_bank, tanks[t, 10], tanks[t, 5], tanks[t, 6], tanks[t, 7])
        hp = min(hp, p_b / PA_PER_BAR)
    out[I_HP_AIR] = hp
    gauges[0] = out[I_MBT_FWD]
    gauges[1] = out[I_MBT_AFT]
    gauges[2] = hp
    for c in range(n):
        v = out[c] + bias[c]
        if extra[c] > 0.0:
            v += extra[c] * gauss(seed, k, c + 64)
        if stuck[c]:
            v = last[c]
        out[c] = v
        last[c] = v
        valid[c] = 0 if dropout[c] else 1


@dataclass
class SensorFault:
    """A fault on one channel from t_start_s for duration_s (inf = for ever)."""

    channel: str
    kind: str                 # "dropout" | "stuck" | "bias" | "noise"
    t_start_s: float
    duration_s: float = float("inf")
    value: float = 0.0        # bias, or added noise σ

    def __post_init__(self) -> None:
        if self.channel not in CHANNELS:
            raise KeyError(f"unknown sensor channel {self.channel!r}; channels: "
                           f"{', '.join(CHANNELS)}")
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown sensor fault kind {self.kind!r}; kinds: "
                             f"{', '.join(FAULT_KINDS)}")

    def active(self, t: float) -> bool:
        """Active at time t (within 1 ns of an edge counts as on it: floating-point step
        times)."""
        return self.t_start_s - 1e-9 <= t < self.t_start_s + self.duration_s - 1e-9


@dataclass
class Reading:
    """One sample of every channel; ``valid[i]`` is 0 where the channel dropped out."""

    t_s: float
    values: np.ndarray
    valid: np.ndarray

    def as_dict(self) -> dict[str, float]:
        return dict(zip(CHANNELS, self.values.tolist(), strict=True))


@dataclass
class SensorSuite:
    """The instruments of one vehicle (arrays the compiled :func:`measure` works on).

    ``apply_faults(t)`` sets the fault arrays for time t (call it when a fault starts or ends);
    ``measure(k, x)`` samples step k into ``out``/``valid`` (preallocated, overwritten).
    """

    vehicle: object
    seed: int = 0
    faults: list[SensorFault] = field(default_factory=list)

    def __post_init__(self) -> None:
        s = self.vehicle.values["sensors"]
        env = self.vehicle.values["environment"]
        si = self.vehicle.state_index
        self.src = np.array([si[_SOURCE[c]] if c in _SOURCE else -1 for c in CHANNELS],
                            dtype=np.int64)
        self.sigma = np.array([float(s[_NOISE_KEY[c]]) if c in _NOISE_KEY else 0.0
                               for c in CHANNELS])
        self.env = np.array([env["rho_kgpm3"], env["g_mps2"], env["p_atm_pa"], env["T_sea_K"]])
        self.tanks = np.ascontiguousarray(self.vehicle.params[1])
        self.air0 = int(si["bank_air_kg_fwd"])
        n = N_CHANNELS
        self.bias, self.extra, self.last = np.zeros(n), np.zeros(n), np.zeros(n)
        self.stuck = np.zeros(n, dtype=np.uint8)
        self.dropout = np.zeros(n, dtype=np.uint8)
        self.out = np.zeros(n)
        self.valid = np.ones(n, dtype=np.uint8)
        self.gauges = np.zeros(len(GAUGES))
        self.seed = int(self.seed) & 0xFFFFFFFFFFFFFFFF
        for f in self.faults:
            if not isinstance(f, SensorFault):
                raise TypeError(f"sensor faults must be SensorFault, got {f!r}")
        self.apply_faults(0.0)

    def change_times(self) -> list[float]:
        """The times at which a fault starts or ends (the runner applies faults there)."""
        ts = {f.t_start_s for f in self.faults}
        ts |= {f.t_start_s + f.duration_s for f in self.faults if math.isfinite(f.duration_s)}
        return sorted(ts)

    def apply_faults(self, t: float) -> None:
        """Set the fault arrays to the faults active at time t."""
        self.bias[:] = 0.0
        self.extra[:] = 0.0
        self.dropout[:] = 0
        stuck = np.zeros_like(self.stuck)
        for f in self.faults:
            if not f.active(t):
                continue
            i = CHANNELS.index(f.channel)
            if f.kind == "dropout":
                self.dropout[i] = 1
            elif f.kind == "stuck":
                stuck[i] = 1
            elif f.kind == "bias":
                self.bias[i] += f.value
            else:
                self.extra[i] = math.hypot(self.extra[i], f.value)
        self.stuck[:] = stuck

    def measure(self, k: int, x: np.ndarray) -> Reading:
        """Sample step k (time k·dt is the caller's) from the true state x."""
        measure(x, k, self.seed, self.src, self.sigma, self.bias, self.extra, self.stuck,
                self.dropout, self.last, self.tanks, self.air0, self.env, self.out, self.valid,
                self.gauges)
        return Reading(float(k), self.out, self.valid)
