"""Identify the EPS linear approximation models from the plant with the autopilot closed.

For each speed on a grid the firmware's autopilot flies the plant model (in one process) through
small order steps, and least squares fits the closed-loop limit-parameter dynamics:

    depth (rd 2):  z̈ = a₁ż + a₀z + b₀·z_order + c₀
    pitch (rd 2):  θ̈ = a₁θ̇ + a₀θ + b₀·θ_cmd + c₀
    speed (rd 1):  U̇ = a₀U + b₀·U_order + c₀

with b₀ = −a₀ and c₀ = 0 (each loop settles on its order); what the fit leaves is Δ, the
modelling error the network learns.

The table is written to ``firmware_py/data/eps_model_<vehicle>.json`` with the command that made
it; the firmware schedules the coefficients on speed. ``python -m subeps.tools.linear_model``.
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
SPEEDS_KN = (4.0, 8.0, 12.0, 16.0, 20.0)
DT = 0.05


def _fly(v, kn: float, depth_orders, pitch_orders, speed_orders, duration: float):
    """Autopilot on the plant; orders are step functions (t → value or None)."""
    t = trim_level(v, kn, 150.0)
    x, u = t.x.copy(), t.u.copy()
    ap = Autopilot(load_gains(v.name), DT)
    ap.reset(150.0, x[0])
    rows = []
    for k in range(int(duration / DT)):
        tt = k * DT
        zd = (-x[0] * math.sin(x[10]) + x[1] * math.cos(x[10]) * math.sin(x[9])
              + x[2] * math.cos(x[10]) * math.cos(x[9]))
        z_order = depth_orders(tt)
        th_cmd = ap.depth_stage(z_order, x[8], zd, x[0])
        p_order = pitch_orders(tt)
        if p_order is not None:
            th_cmd = p_order
        ap.attitude_stage(th_cmd, x[10], x[4], zd, x[0])
        ap.heading_stage(0.0, x[11], x[5], x[0])
        s_order = speed_orders(tt)
        ap.speed_stage(s_order, x[0])
        u[:4] = ap.stern_cmd, ap.sail_cmd, ap.rudder_cmd, ap.rpm_cmd
        rows.append((tt, x[8], zd, x[10], x[4], x[0], z_order, th_cmd, s_order))
        v.step_inplace(x, u, DT, 1)
    return np.array(rows)


def _fit(y, yd, rate, order, rd: int) -> dict:
    """Least squares with b₀ = −a₀ and c₀ = 0: the loops have integral action, so the
    parameter settles on its order; fitting the offset freely only absorbs the operating point.
    """
    e = y - order
    A = np.column_stack([yd, e]) if rd == 2 else e[:, None]
    coef, *_ = np.linalg.lstsq(A, rate, rcond=None)
    a1, a0 = (coef[0], coef[1]) if rd == 2 else (0.0, coef[0])
    resid = rate - A @ coef
    return {"a0": float(a0), "a1": float(a1), "b0": float(-a0), "c0": 0.0,
            "rms_residual": float(np.sqrt(np.mean(resid ** 2)))}


def identify(vehicle: str = "suboff70") -> dict:
    v = load_vehicle(vehicle)
    table: dict = {"speed_kn": [], "depth": [], "pitch": [], "speed": []}
    for kn in SPEEDS_KN:
        U = kn * KNOT
        # depth: ±15 m steps
        d = _fly(v, kn, lambda t: 150.0 + (15.0 if 20 < t < 160 else 0.0)
                 - (15.0 if 160 <= t < 300 else 0.0), lambda t: None, lambda t, U=U: U, 360.0)
        zdd = np.gradient(d[:, 2], DT)
        depth = _fit(d[:, 1], d[:, 2], zdd, d[:, 6], 2)
        # pitch: ±3° pitch-command steps
        p = _fly(v, kn, lambda t: 150.0,
                 lambda t: math.radians(3.0) if 10 < t < 40 else
                 (math.radians(-3.0) if 40 <= t < 70 else 0.0), lambda t, U=U: U, 90.0)
        thdd = np.gradient(p[:, 4], DT)
        pitch = _fit(p[:, 3], p[:, 4], thdd, p[:, 7], 2)
        # speed: ±1 kn steps
        s = _fly(v, kn, lambda t: 150.0, lambda t: None,
                 lambda t, U=U: (U + (KNOT if 20 < t < 220 else 0.0)
                                 - (KNOT if 220 <= t < 420 else 0.0)),
                 480.0)
        ud = np.gradient(s[:, 5], DT)
        speed = _fit(s[:, 5], None, ud, s[:, 8], 1)
        table["speed_kn"].append(kn)
        table["depth"].append(depth)
        table["pitch"].append(pitch)
        table["speed"].append(speed)
    return {"schema": 1, "vehicle": v.name, "vehicle_sha256": v.sha256,
            "autopilot_sha256": hashlib.sha256(
                (OUT_DIR / f"autopilot_{v.name}.toml").read_bytes()).hexdigest(),
            "command": "python -m subeps.tools.linear_model --vehicle " + v.name,
            "models": {"depth": "zdd = a1*zd + a0*z + b0*z_order + c0",
                       "pitch": "thdd = a1*thd + a0*th + b0*th_cmd + c0",
                       "speed": "ud = a0*u + b0*u_order + c0"},
            **table}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--vehicle", default="suboff70")
    ap.add_argument("--out", help="output JSON (default firmware_py/data/eps_model_<vehicle>.json)")
    args = ap.parse_args(argv)
    table = identify(args.vehicle)
    out = Path(args.out) if args.out else OUT_DIR / f"eps_model_{args.vehicle}.json"
    out.write_text(json.dumps(table, indent=1) + "\n")
    for ch in ("depth", "pitch", "speed"):
        for kn, m in zip(table["speed_kn"], table[ch], strict=True):
            w = math.sqrt(max(-m["a0"], 0.0))
            print(f"  {ch:5s} {kn:4.0f} kn: a1={m['a1']:+.4f} a0={m['a0']:+.5f} "
                  f"b0={m['b0']:+.5f} c0={m['c0']:+.4f} (ω={w:.3f} rad/s) "
                  f"rms={m['rms_residual']:.2e}")
    print(f"  wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
