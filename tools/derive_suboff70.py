"""Derive the geometric numbers of the ``suboff70`` vehicle file from the SUBOFF offsets.

The DARPA SUBOFF hull is analytic (Groves, Huang & Chang 1989, DTRC/SHD-1298-01): forebody,
parallel middle body, afterbody and cap as closed-form radii in feet. Scaled to 70 m, this tool
computes the strip table used by the crossflow integral, the displacement, centre of buoyancy and
wetted area, and fits the resistance form factor to the Liu & Huang (1998) towing-tank data.
``python -m subeps.tools.derive_suboff70`` prints the ``[geometry]`` numbers; a test checks that the
shipped vehicle file holds exactly what this derivation gives.
"""

from __future__ import annotations

import math

import numpy as np

from subeps.firmware_py.signals import KNOT_MPS

FT = 0.3048
R_MAX_FT = 0.8333333
L_OA_MODEL_M = 4.356
L_PP_MODEL_M = 4.261
ORIGIN_FROM_NOSE_MODEL_M = 2.013
APPENDAGE_AREA_FACTOR = 6.338 / 5.988   # fully appended / bare hull wetted area (estimate)

# Liu & Huang (1998): fully appended SUBOFF without ring wing, speed (kn) -> resistance (N).
RESISTANCE_DATA = ((5.93, 102.3), (10.0, 283.8), (11.85, 389.2), (13.92, 526.6),
                   (16.0, 675.6), (17.79, 821.1))
RHO_TANK = 998.0          # fresh water at ≈15 °C (towing tank)
NU_TANK = 1.14e-6


def suboff_radius_ft(x_ft: np.ndarray) -> np.ndarray:
    """SUBOFF hull radius (ft) at x (ft from the nose), Groves et al. 1989 eqs."""
    x = np.asarray(x_ft, dtype=float)
    r = np.zeros_like(x)
    fore = x <= 3.333333
    a = 0.3 * x[fore] - 1.0
    r[fore] = R_MAX_FT * np.clip(1.126395101 * x[fore] * a**4 + 0.442874707 * x[fore]**2 * a**3
                                 + 1.0 - a**4 * (1.2 * x[fore] + 1.0), 0.0, None) ** (1 / 2.1)
    mid = (x > 3.333333) & (x <= 10.645833)
    r[mid] = R_MAX_FT
    aft = (x > 10.645833) & (x <= 13.979167)
    xi = (13.979167 - x[aft]) / 3.333333
    rh, k0, k1 = 0.1175, 10.0, 44.6244
    r[aft] = R_MAX_FT * np.sqrt(
        rh**2 + rh * k0 * xi**2 + (20 - 20 * rh**2 - 4 * rh * k0 - k1 / 3) * xi**3
        + (-45 + 45 * rh**2 + 6 * rh * k0 + k1) * xi**4
        + (36 - 36 * rh**2 - 4 * rh * k0 - k1) * xi**5
        + (-10 + 10 * rh**2 + rh * k0 + k1 / 3) * xi**6)
    cap = x > 13.979167
    r[cap] = rh * R_MAX_FT * np.sqrt(np.clip(1 - (3.2818 * (x[cap] - 13.979167))**2, 0, None))
    return r


def ittc57_cf(re: float) -> float:
    """ITTC-1957 model-ship correlation line."""
    return 0.075 / (math.log10(re) - 2.0) ** 2


def derive(l_oa: float = 70.0, n_strips: int = 40) -> dict:
    """Scaled geometry, strip table and resistance form factor for a SUBOFF hull of l_oa m."""
    lam = l_oa / L_OA_MODEL_M
    x_ft = np.linspace(0.0, 14.2917, 400_001)
    r_m = suboff_radius_ft(x_ft) * FT * lam
    x_nose = x_ft * FT * lam
    area = math.pi * r_m**2
    volume = float(np.trapezoid(area, x_nose))
    x_b_nose = float(np.trapezoid(area * x_nose, x_nose) / volume)
    dr = np.gradient(r_m, x_nose)
    wetted = float(np.trapezoid(2 * math.pi * r_m * np.sqrt(1 + dr**2), x_nose))
    origin = ORIGIN_FROM_NOSE_MODEL_M * lam
    edges = np.linspace(0.0, l_oa, n_strips + 1)
    centres = 0.5 * (edges[1:] + edges[:-1])
    r_centres = suboff_radius_ft(centres / lam / FT) * FT * lam

    s_model = 5.988 * APPENDAGE_AREA_FACTOR
    ratios = []
    for v_kn, r_n in RESISTANCE_DATA:
        v = v_kn * KNOT_MPS
        ct = r_n / (0.5 * RHO_TANK * s_model * v**2)
        ratios.append(ct / ittc57_cf(v * L_PP_MODEL_M / NU_TANK))
    form_factor = float(np.mean(ratios)) - 1.0
    return {
        "scale": lam,
        "L_oa_m": l_oa,
        "L_ref_m": L_PP_MODEL_M * lam,
        "D_max_m": 2 * R_MAX_FT * FT * lam,
        "origin_from_nose_m": origin,
        "displacement_m3": volume,
        "x_B_m": origin - x_b_nose,
        "wetted_area_m2": wetted * APPENDAGE_AREA_FACTOR,
        "strip_x_m": [round(float(origin - c), 4) for c in centres],
        "strip_dx_m": round(float(l_oa / n_strips), 6),
        "strip_radius_m": [round(float(r), 4) for r in r_centres],
        "form_factor": form_factor,
        "form_factor_spread": (min(ratios) - 1.0, max(ratios) - 1.0),
    }


def main() -> None:
    d = derive()
    for k, v in d.items():
        print(f"{k} = {v!r}")


if __name__ == "__main__":
    main()
