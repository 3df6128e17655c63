"""Identify the heave model of the firmware's flooding detector from the plant.

The heave equation of the boat at small incidence (Gertler–Hagen, body axes, z down),

    (m − Z_ẇ)·ẇ = (m + Z_q)·u·q + Z_w·u·w + Z_ww·w|w| + Z_δs·u²·δs + Z_δb·u²·δb + Z_qq·q|q| + ΔW·g,

is divided by the heave inertia m − Z_ẇ, so that ẇ = φᵀc + ΔW·g/(m − Z_ẇ) with the regressors
φ = (u·q, u·w, w|w|, u²·δs, u²·δb, q|q|). A neutral boat has ΔW = 0; the coefficients c are
fitted by least squares to the plant's exact ẇ (``Vehicle.derivative``) while the firmware's
autopilot flies it through depth, speed and heading changes at several speeds, so the fit covers
what the crossflow strip integral and the planes' stall add to the linear derivatives. What the
firmware's observer (``firmware_py/heave.py``) cannot explain with φᵀc it reads as heaviness ΔW.

The heave inertia m − Z_ẇ (for tonnes) comes from the vehicle file: m = ρ∇ (neutral with the
MBTs flooded) and Z_ẇ = Z_ẇ'·½ρL³.

Written to ``firmware_py/data/heave_model_<vehicle>.json`` with the command that made it.
``python -m subeps.tools.heave_model``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np

from subeps.firmware_py.autopilot import Autopilot, load_gains
from subeps.sim.trim import KNOT, trim_level
from subeps.sim.vehicle import load_vehicle

OUT_DIR = Path(__file__).resolve().parents[1] / "firmware_py" / "data"
REGRESSORS = ("u*q", "u*w", "w*|w|", "u^2*stern_plane", "u^2*sail_plane", "q*|q|")
SPEEDS_KN = (3.0, 5.0, 8.0, 12.0, 16.0, 20.0)
DT = 0.05


def regressors(u: float, w: float, q: float, stern_rad: float, sail_rad: float) -> tuple:
    """φ in the order of REGRESSORS (SI units, plane angles positive = dive)."""
    return (u * q, u * w, w * abs(w), u * u * stern_rad, u * u * sail_rad, q * abs(q))


def _fly(v, kn: float, orders, duration_s: float) -> np.ndarray:
    """The autopilot flies the plant from a level trim at 100 m; rows (φ..., ẇ)."""
    si = v.state_index
    tr = trim_level(v, kn, 100.0)
    x, u = tr.x.copy(), tr.u.copy()
    ap = Autopilot(load_gains(v.name), DT)
    ap.reset(100.0, x[si["u_mps"]])
    depth, speed, heading = 100.0, kn * KNOT, 0.0
    pending = sorted(orders)
    rows = []
    for k in range(int(round(duration_s / DT))):
        t = k * DT
        while pending and pending[0][0] <= t:
            _, d, s, h = pending.pop(0)
            depth = depth if d is None else d
            speed = speed if s is None else s * KNOT
            heading = heading if h is None else h
        uu, w, q = x[si["u_mps"]], x[si["w_mps"]], x[si["q_radps"]]
        th, ph = x[si["theta_rad"]], x[si["phi_rad"]]
        zd = (-uu * math.sin(th) + x[si["v_mps"]] * math.cos(th) * math.sin(ph)
              + w * math.cos(th) * math.cos(ph))
        ap.attitude_stage(ap.depth_stage(depth, x[si["z_m"]], zd, uu), th, q, zd, uu)
        ap.heading_stage(heading, x[si["psi_rad"]], x[si["r_radps"]], uu)
        ap.speed_stage(speed, uu)
        u[:4] = ap.stern_cmd, ap.sail_cmd, ap.rudder_cmd, ap.rpm_cmd
        wdot = v.derivative(x, u)[si["w_mps"]]
        rows.append((*regressors(uu, w, q, x[si["stern_plane_rad"]], x[si["sail_plane_rad"]]),
                     wdot))
        v.step_inplace(x, u, DT, 1)
    return np.array(rows)


def identify(vehicle: str = "suboff70") -> dict:
    v = load_vehicle(vehicle)
    runs = []
    for kn in SPEEDS_KN:
        # (time, depth order, speed order kn, heading order rad): dive 60 m, slow down and
        # rise 80 m, turn 90° and speed up again
        orders = [(5.0, 160.0, None, None), (150.0, 80.0, 0.7 * kn, None),
                  (300.0, None, kn, math.radians(90.0))]
        runs.append(_fly(v, kn, orders, 420.0))
    data = np.vstack(runs)
    A, y = data[:, :-1], data[:, -1]
    c, *_ = np.linalg.lstsq(A, y, rcond=None)
    resid = y - A @ c
    env, geo, hydro = v.values["environment"], v.values["geometry"], v.values["hydro"]
    rho, g, L = env["rho_kgpm3"], env["g_mps2"], geo["L_ref_m"]
    m_kg = rho * geo["displacement_m3"]
    heave_inertia = m_kg - hydro["Z_wdot"] * 0.5 * rho * L ** 3
    t_per = heave_inertia / g / 1000.0
    return {"schema": 1, "vehicle": v.name, "vehicle_sha256": v.sha256,
            "autopilot_sha256": hashlib.sha256(
                (OUT_DIR / f"autopilot_{v.name}.toml").read_bytes()).hexdigest(),
            "command": "python -m subeps.tools.heave_model --vehicle " + v.name,
            "model": "wdot = sum(c_i * phi_i) + heaviness_kg * g / heave_inertia_kg",
            "regressors": list(REGRESSORS),
            "c": [float(a) for a in c],
            "heave_inertia_kg": float(heave_inertia),
            "heave_inertia_source": "vehicle file: rho*displacement - Z_wdot'*0.5*rho*L_ref^3",
            "g_mps2": float(g),
            "speeds_kn": list(SPEEDS_KN),
            "rms_residual_mps2": float(np.sqrt(np.mean(resid ** 2))),
            "rms_residual_t": float(np.sqrt(np.mean(resid ** 2)) * t_per),
            "max_residual_t": float(np.max(np.abs(resid)) * t_per)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", default="suboff70")
    ap.add_argument("--out", help="output JSON (default: "
                    "firmware_py/data/heave_model_<vehicle>.json)")
    args = ap.parse_args(argv)
    table = identify(args.vehicle)
    out = Path(args.out) if args.out else OUT_DIR / f"heave_model_{args.vehicle}.json"
    out.write_text(json.dumps(table, indent=1) + "\n")
    for name, c in zip(table["regressors"], table["c"], strict=True):
        print(f"  c[{name:16s}] = {c:+.6e}")
    print(f"  heave inertia {table['heave_inertia_kg']:.4g} kg; residual rms "
          f"{table['rms_residual_t']:.2f} t, max {table['max_residual_t']:.2f} t (equivalent "
          f"heaviness)")
    print(f"  wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
