"""Initial conditions and level trim for the ``submarine`` model family."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from subeps.firmware_py.signals import KNOT_MPS
from subeps.sim.vehicle import Vehicle


def initial_state(vehicle: Vehicle, depth_m: float = 100.0, speed_mps: float = 0.0,
                  heading_rad: float = 0.0) -> np.ndarray:
    """A level state at depth: HP banks charged, MBTs flooded, no flooding, planes at zero."""
    x = vehicle.model.initial_state(vehicle, depth_m, speed_mps)
    x[vehicle.state_index["psi_rad"]] = heading_rad
    return x


@dataclass
class Trim:
    """A level trim: state and input vectors, and the largest remaining acceleration."""

    x: np.ndarray
    u: np.ndarray
    speed_kn: float
    depth_m: float
    rpm: float
    stern_plane_rad: float
    sail_plane_rad: float
    roll_rad: float
    residual: float


def trim_level(vehicle: Vehicle, speed_kn: float, depth_m: float = 100.0,
               x_base: np.ndarray | None = None, use_sail_plane: bool = True) -> Trim:
    """Solve for shaft rpm, stern plane, sail plane and heel giving a steady level run.

    Level means θ = 0 and w = 0 at the given speed and depth; the unknowns zero u̇, ẇ, q̇, ṗ and
    the shaft acceleration. ``x_base`` carries ballast/flooding states (defaults to
    :func:`initial_state`).
    """
    idx, iu = vehicle.state_index, vehicle.input_index
    x0 = initial_state(vehicle, depth_m) if x_base is None else np.array(x_base, dtype=float)
    U = speed_kn * KNOT_MPS
    x0[idx["u_mps"]] = U
    x0[[idx[k] for k in ("v_mps", "w_mps", "p_radps", "q_radps", "r_radps", "theta_rad")]] = 0.0
    x0[idx["z_m"]] = depth_m
    u0 = vehicle.zero_input()
    rpm_max = vehicle.values["shaft"]["rpm_max"]
    acc = [idx[k] for k in ("u_mps", "w_mps", "q_radps", "p_radps", "shaft_rpm")]

    def build(z):
        rpm, ds, db, phi = z
        x = x0.copy()
        u = u0.copy()
        x[idx["shaft_rpm"]] = rpm
        u[iu["rpm_cmd"]] = rpm
        x[idx["stern_plane_rad"]] = u[iu["stern_plane_cmd_rad"]] = ds
        x[idx["sail_plane_rad"]] = u[iu["sail_plane_cmd_rad"]] = db if use_sail_plane else 0.0
        x[idx["phi_rad"]] = phi
        return x, u

    scale = np.array([0.01, 1e-3, 1e-3, 1e-3, 1.0])

    def residual(z):
        x, u = build(z)
        d = vehicle.derivative(x, u)
        return d[acc] / scale

    guess = np.array([rpm_max * speed_kn / vehicle.values["limits"]["speed_max_kn"],
                      0.0, 0.0, 0.0])
    sol = least_squares(residual, guess, x_scale=np.array([10.0, 0.01, 0.01, 0.01]),
                        xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=400)
    x, u = build(sol.x)
    d = vehicle.derivative(x, u)
    return Trim(x=x, u=u, speed_kn=speed_kn, depth_m=depth_m, rpm=float(sol.x[0]),
                stern_plane_rad=float(sol.x[1]), sail_plane_rad=float(sol.x[2]),
                roll_rad=float(sol.x[3]), residual=float(np.max(np.abs(d[acc]))))
