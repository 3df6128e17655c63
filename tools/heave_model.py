"""Identify the heave model of the firmware's flooding detector from the plant.

The heave equation of the boat (Gertler–Hagen, body axes, z down) divided by the heave inertia
m − Z_ẇ gives ẇ = φᵀc + ΔW·g/(m − Z_ẇ) with the regressors

    φ = (u·q, u·w, w|w|, u²·δs*, u²·δb*, q|q|, w|q|, q|w|, v², r², v·r, v·p, p·r, q̇),

δ* the plane angle clipped at its stall angle (lift stops growing there), w|q| and q|w| the
cross terms of Feldman's crossflow strip integral ∫(w − xq)|w − xq| dx, v², r², v·r the heave
force of a turn (Gertler–Hagen Z_vv, Z_rr, Z_vr) and v·p, p·r the rigid-body coupling and
Z_pr of a heeled one, and q̇ the heave equation's pitch-acceleration coupling
(m·x_G + Z_q̇)·q̇ — a pull-out from a steep angle pitches the boat at up to 0.5°/s², which without
it read as tonnes of heaviness. A neutral boat has
ΔW = 0; the coefficients c are fitted by least squares to the plant's exact ẇ
(``Vehicle.derivative`` at the recorded state and applied inputs) while the firmware flies the
plant through the one closed-loop runner (:mod:`subeps.hil.loop`, EPS off, sensor noise on,
its flooding detectors off):
depth, speed and heading changes and pitch orders up to ±30° with the pull-outs after them, at
3–20 kn, deeper than :data:`MIN_DEPTH_M`. What the firmware's observer
(``firmware_py/heave.py``) cannot explain with φᵀc it reads as heaviness ΔW: the residual, in
tonnes, is the noise floor of flooding detection.

Written to ``firmware_py/data/heave_model_<vehicle>.json`` with the command that made it.
``python -m subeps.tools.heave_model``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from subeps.firmware_py.heave import REGRESSORS
from subeps.hil.loop import run
from subeps.hil.scenario import Order, Scenario
from subeps.sim.vehicle import load_vehicle

OUT_DIR = Path(__file__).resolve().parents[1] / "firmware_py" / "data"
SPEEDS_KN = (3.0, 5.0, 8.0, 12.0, 16.0, 20.0)
RATE_HZ = 20.0
MIN_DEPTH_M = 20.0   # near the surface the hull emerges: the flood detector does not judge there


def regressors(u, w, q, stern_rad, sail_rad, stern_stall, sail_stall, v, r, p,
               qdot) -> np.ndarray:
    """φ (rows of REGRESSORS) for arrays of the states (SI, plane angles positive = dive)."""
    ds = np.clip(stern_rad, -stern_stall, stern_stall)
    db = np.clip(sail_rad, -sail_stall, sail_stall)
    return np.stack([u * q, u * w, w * np.abs(w), u * u * ds, u * u * db, q * np.abs(q),
                     w * np.abs(q), q * np.abs(w), v * v, r * r, v * r, v * p, p * r, qdot],
                    axis=1)


def flights(vehicle: str) -> list[Scenario]:
    """The identification runs: per speed a depth/speed/heading run and a pitch-order run."""
    out = []
    for i, kn in enumerate(SPEEDS_KN):
        base = dict(path="<heave_model>", vehicle=vehicle, eps=False, link="inproc",
                    rate_hz=RATE_HZ, speed_kn=kn, seed=100 + i)
        out.append(Scenario(name=f"manoeuvres_{kn:g}kn", duration_s=420.0, depth_m=100.0,
                            orders=(Order(5.0, depth_m=160.0),
                                    Order(150.0, depth_m=80.0, speed_kn=0.7 * kn),
                                    Order(300.0, speed_kn=kn, heading_deg=90.0)), **base))
        out.append(Scenario(name=f"turns_{kn:g}kn", duration_s=300.0, depth_m=120.0,
                            orders=(Order(5.0, heading_deg=180.0), Order(100.0, heading_deg=10.0),
                                    Order(200.0, heading_deg=200.0, depth_m=160.0)), **base))
        out.append(Scenario(name=f"pitch_orders_{kn:g}kn", duration_s=360.0, depth_m=150.0,
                            orders=(Order(5.0, pitch_deg=-15.0), Order(35.0, depth_m=150.0),
                                    Order(110.0, pitch_deg=30.0), Order(140.0, depth_m=130.0),
                                    Order(220.0, pitch_deg=-30.0), Order(245.0, depth_m=150.0)),
                            **base))
    return out


def _observing_firmware(sc: Scenario):
    """The scenario's firmware with its flooding detectors off and no heave model (the one being
    fitted): a false alarm would start an emergency blow and end the flight's use for the fit."""
    from subeps.firmware_py.firmware import Firmware

    return Firmware(sc.vehicle, sc.rate_hz, eps=sc.eps, flood_detection=False)


def identify(vehicle: str = "suboff70") -> dict:
    v = load_vehicle(vehicle)
    si = v.state_index
    stern_stall = v.values["stern_plane"]["stall_rad"]
    sail_stall = v.values["sail_plane"]["stall_rad"]
    A, y, steep = [], [], []
    for sc in flights(vehicle):
        rec = run(sc, firmware=_observing_firmware(sc))
        normal = np.flatnonzero(rec.log["mode"] != 0)
        tr = rec.truth[: normal[0] if normal.size else len(rec.truth)]   # up to any casualty
        tr = tr[tr["z_m"] > MIN_DEPTH_M]                # submerged (the detector's range)
        flat = tr.view(np.float64).reshape(len(tr), -1)
        ns, ni = v.n_state, v.n_input
        xdot = np.array([v.derivative(r[1:1 + ns], r[1 + ns:1 + ns + ni]) for r in flat])
        wdot, qdot = xdot[:, si["w_mps"]], xdot[:, si["q_radps"]]
        A.append(regressors(tr["u_mps"], tr["w_mps"], tr["q_radps"], tr["stern_plane_rad"],
                            tr["sail_plane_rad"], stern_stall, sail_stall, tr["v_mps"],
                            tr["r_radps"], tr["p_radps"], qdot))
        y.append(wdot)
        steep.append(np.abs(tr["theta_rad"]) > np.radians(12.0))
    A, y, steep = np.vstack(A), np.concatenate(y), np.concatenate(steep)
    c, *_ = np.linalg.lstsq(A, y, rcond=None)
    resid = y - A @ c
    env, geo, hydro = v.values["environment"], v.values["geometry"], v.values["hydro"]
    rho, g, L = env["rho_kgpm3"], env["g_mps2"], geo["L_ref_m"]
    heave_inertia = rho * geo["displacement_m3"] - hydro["Z_wdot"] * 0.5 * rho * L ** 3
    t_per = heave_inertia / g / 1000.0
    return {"schema": 5, "vehicle": v.name, "vehicle_sha256": v.sha256,
            "autopilot_sha256": hashlib.sha256(
                (OUT_DIR / f"autopilot_{v.name}.toml").read_bytes()).hexdigest(),
            "command": "python -m subeps.tools.heave_model --vehicle " + v.name,
            "model": "wdot = sum(c_i * phi_i) + heaviness_kg * g / heave_inertia_kg",
            "regressors": list(REGRESSORS),
            "c": [float(a) for a in c],
            "stern_stall_rad": float(stern_stall), "sail_stall_rad": float(sail_stall),
            "stall_source": "vehicle file: stern_plane.stall_rad, sail_plane.stall_rad",
            "heave_inertia_kg": float(heave_inertia),
            "heave_inertia_source": "vehicle file: rho*displacement - Z_wdot'*0.5*rho*L_ref^3",
            "g_mps2": float(g),
            "speeds_kn": list(SPEEDS_KN),
            "rms_residual_t": float(np.sqrt(np.mean(resid ** 2)) * t_per),
            "max_residual_t": float(np.max(np.abs(resid)) * t_per),
            "max_residual_level_t": float(np.max(np.abs(resid[~steep])) * t_per),
            "max_residual_steep_t": float(np.max(np.abs(resid[steep])) * t_per)}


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
        print(f"  c[{name:18s}] = {c:+.6e}")
    print(f"  heave inertia {table['heave_inertia_kg']:.4g} kg; residual rms "
          f"{table['rms_residual_t']:.2f} t, max {table['max_residual_t']:.2f} t (|pitch| ≤ 12°: "
          f"{table['max_residual_level_t']:.2f} t, steeper: {table['max_residual_steep_t']:.2f} "
          "t; equivalent heaviness)")
    print(f"  wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
