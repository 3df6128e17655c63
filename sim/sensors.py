"""Sensor model of the plant: what the boat's instruments report about the true state.

Depth comes from a pressure gauge (p = p_atm + ρ·g·z, inverted with the nominal ρ and g), attitude
and rates from an INS, speed through water from an EM log (surge u), actuator positions from
their feedback transducers and shaft speed from a tachometer. Each channel adds seeded Gaussian
noise (σ from the vehicle file) and can be stuck, biased or dropped (sensor faults for the
firmware's failsafes). Same seed and same calls give the same readings, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from subeps.sim.vehicle import Vehicle

CHANNELS = ("depth_m", "roll_rad", "pitch_rad", "yaw_rad", "p_radps", "q_radps", "r_radps",
            "speed_mps", "stern_plane_rad", "sail_plane_rad", "rudder_rad", "shaft_rpm")


@dataclass
class SensorFault:
    """A fault on one channel from t_start_s for duration_s (inf = for ever)."""

    channel: str
    kind: str                 # "dropout" | "stuck" | "bias" | "noise"
    t_start_s: float
    duration_s: float = float("inf")
    value: float = 0.0        # bias or added noise σ

    def active(self, t: float) -> bool:
        return self.t_start_s <= t < self.t_start_s + self.duration_s


@dataclass
class Reading:
    """One sample of every channel; ``valid[i]`` is False where the channel dropped out."""

    t_s: float
    values: np.ndarray
    valid: np.ndarray

    def as_dict(self) -> dict[str, float]:
        return dict(zip(CHANNELS, self.values.tolist(), strict=True))


@dataclass
class SensorModel:
    """Noisy instruments over a vehicle's true state."""

    vehicle: Vehicle
    seed: int = 0
    faults: list[SensorFault] = field(default_factory=list)

    def __post_init__(self) -> None:
        s = self.vehicle.values["sensors"]
        env = self.vehicle.values["environment"]
        self._rng = np.random.default_rng(self.seed)
        self._rho_g = env["rho_kgpm3"] * env["g_mps2"]
        self._p_atm = env["p_atm_pa"]
        self._sigma = np.array([s["depth_noise_m"], *[s["attitude_noise_rad"]] * 3,
                                *[s["rate_noise_radps"]] * 3, s["speed_noise_mps"],
                                *[s["actuator_noise_rad"]] * 3, s["rpm_noise"]])
        idx = self.vehicle.state_index
        self._src = np.array([idx[k] for k in ("z_m", "phi_rad", "theta_rad", "psi_rad",
                                               "p_radps", "q_radps", "r_radps", "u_mps",
                                               "stern_plane_rad", "sail_plane_rad",
                                               "rudder_rad", "shaft_rpm")])
        self._stuck: dict[int, float] = {}
        self._last = np.zeros(len(CHANNELS))
        for f in self.faults:
            if f.channel not in CHANNELS:
                raise KeyError(f"unknown sensor channel {f.channel!r}; channels: "
                               f"{', '.join(CHANNELS)}")
            if f.kind not in ("dropout", "stuck", "bias", "noise"):
                raise ValueError(f"unknown sensor fault kind {f.kind!r}")

    def pressure_pa(self, depth_m: float) -> float:
        return self._p_atm + self._rho_g * depth_m

    def measure(self, t_s: float, x: np.ndarray) -> Reading:
        """Sample all channels at time t from the true state x."""
        true = x[self._src].astype(np.float64)
        noise = self._rng.standard_normal(len(CHANNELS)) * self._sigma
        vals = true + noise
        p = self.pressure_pa(true[0]) + noise[0] * self._rho_g
        vals[0] = (p - self._p_atm) / self._rho_g
        valid = np.ones(len(CHANNELS), dtype=bool)
        for f in self.faults:
            i = CHANNELS.index(f.channel)
            if not f.active(t_s):
                if f.kind == "stuck":
                    self._stuck.pop(i, None)
                continue
            if f.kind == "dropout":
                valid[i] = False
            elif f.kind == "stuck":
                vals[i] = self._stuck.setdefault(i, self._last[i])
            elif f.kind == "bias":
                vals[i] += f.value
            elif f.kind == "noise":
                vals[i] += f.value * self._rng.standard_normal()
        self._last = vals.copy()
        return Reading(t_s, vals, valid)
