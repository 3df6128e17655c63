"""Identify the EPS linear approximation models from the plant with the autopilot closed.

For each speed on a grid the firmware (EPS off) flies the plant through the one closed-loop
runner (:mod:`subeps.hil.loop`, sensor noise on) with small order steps, and least squares fits
the closed-loop limit-parameter dynamics on the plant's truth:

    depth (rd 2):  z̈ = a₁ż + a₀z + b₀·z_order + c₀
    pitch (rd 2):  θ̈ = a₁θ̇ + a₀θ + b₀·θ_cmd + c₀
    speed (rd 1):  U̇ = a₀U + b₀·U_order + c₀

with b₀ = −a₀ and c₀ = 0 (each loop settles on its order); what the fit leaves is Δ, the
modelling error the network learns. The orders are the ones each EPS channel limits: the depth
order, the pitch command flown (a pitch order here) and the speed order, as logged.

The table is written to ``firmware_py/data/eps_model_<vehicle>.json`` with the command that made
it; the firmware schedules the coefficients on speed. ``python -m subeps.tools.linear_model``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from collections import namedtuple
from pathlib import Path

import numpy as np

from subeps.hil.loop import run
from subeps.hil.scenario import Order, Scenario

OUT_DIR = Path(__file__).resolve().parents[1] / "firmware_py" / "data"
SPEEDS_KN = (4.0, 8.0, 12.0, 16.0, 20.0)
RATE_HZ = 20.0
DT = 1.0 / RATE_HZ
ROW = ("t_s", "z_m", "zdot_mps", "theta_rad", "q_radps", "u_mps", "depth_order_m",
       "pitch_cmd_rad", "speed_order_mps", "pitch_order")
"""Columns of :func:`flight_rows` (``pitch_order`` is 1 where a pitch order flies the boat)."""
COL = namedtuple("FlightColumn", ROW)(*range(len(ROW)))
"""Named positions of the :data:`ROW` columns (``rows[:, COL.z_m]``)."""


def scenario(vehicle: str, name: str, speed_kn: float, depth_m: float, duration_s: float,
             orders: list[Order], seed: int) -> Scenario:
    """An identification flight: EPS off, in process, at the firmware's rate."""
    return Scenario(name=name, path="<identification>", vehicle=vehicle, eps=False,
                    link="inproc", seed=seed, rate_hz=RATE_HZ, duration_s=duration_s,
                    depth_m=depth_m, speed_kn=speed_kn,
                    orders=tuple(sorted(orders, key=lambda o: o.t_s)))


def flight_rows(sc: Scenario) -> np.ndarray:
    """Fly ``sc``; one row per tick (columns :data:`ROW`) from the plant's truth and the
    firmware's log, up to the first tick the firmware leaves normal mode (a casualty response
    is not the closed loop being identified)."""
    rec = run(sc)
    if rec.plant_stats["error"]:
        raise RuntimeError(f"{sc.name}: {rec.plant_stats['error']}")
    tr, log = rec.truth, rec.log
    off = np.flatnonzero(log["mode"] != 0)
    n = int(off[0]) if off.size else len(tr)
    tr, log = tr[:n], log[:n]
    th, phi = tr["theta_rad"], tr["phi_rad"]
    zd = (-tr["u_mps"] * np.sin(th) + tr["v_mps"] * np.cos(th) * np.sin(phi)
          + tr["w_mps"] * np.cos(th) * np.cos(phi))
    return np.column_stack([tr["t_s"], tr["z_m"], zd, th, tr["q_radps"], tr["u_mps"],
                            log["order_depth_m"], log["pitch_cmd_rad"], log["order_speed_mps"],
                            np.isfinite(log["order_pitch_rad"]).astype(np.float64)])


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
    from subeps.sim.vehicle import load_vehicle

    v = load_vehicle(vehicle)
    table: dict = {"speed_kn": [], "depth": [], "pitch": [], "speed": []}
    for i, kn in enumerate(SPEEDS_KN):
        def fly(name, duration, orders, kn=kn, i=i):
            return flight_rows(scenario(vehicle, f"{name}_{kn:g}kn", kn, 150.0, duration,
                                        orders, seed=200 + 3 * i + len(name)))
        # depth: ±15 m steps
        d = fly("depth", 360.0, [Order(20.0, depth_m=165.0), Order(160.0, depth_m=135.0),
                                 Order(300.0, depth_m=150.0)])
        depth = _fit(d[:, COL.z_m], d[:, COL.zdot_mps], np.gradient(d[:, COL.zdot_mps], DT),
                     d[:, COL.depth_order_m], 2)
        # pitch: ±3° pitch orders
        p = fly("pitch", 90.0, [Order(10.0, pitch_deg=3.0), Order(40.0, pitch_deg=-3.0),
                                Order(70.0, pitch_deg=0.0)])
        keep = p[:, COL.pitch_order] == 1.0
        pitch = _fit(p[keep, COL.theta_rad], p[keep, COL.q_radps],
                     np.gradient(p[:, COL.q_radps], DT)[keep], p[keep, COL.pitch_cmd_rad], 2)
        # speed: ±1 kn steps
        s = fly("speed", 480.0, [Order(20.0, speed_kn=kn + 1.0), Order(220.0, speed_kn=kn - 1.0),
                                 Order(420.0, speed_kn=kn)])
        speed = _fit(s[:, COL.u_mps], None, np.gradient(s[:, COL.u_mps], DT),
                     s[:, COL.speed_order_mps], 1)
        table["speed_kn"].append(kn)
        table["depth"].append(depth)
        table["pitch"].append(pitch)
        table["speed"].append(speed)
    return {"schema": 2, "vehicle": v.name, "vehicle_sha256": v.sha256,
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
