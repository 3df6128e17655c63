"""Model family ``npsauv``: the NPS AUV II of Healey & Lienard (1993), 6 DOF.

Equations of motion in the body frame (SNAME), written the way Healey & Lienard write them:
the acceleration terms (rigid body plus added mass) form the constant mass matrix
``M = M_RB + M_A``; everything else goes on the right-hand side,

    M ν̇ = τ_control + τ_hydrodynamic + τ_crossflow + τ_hydrostatic,

with forces in the prime system (``½ρL²``, ``½ρL³``, ``½ρL⁴``, ``½ρL⁵`` times the matching velocity
products), Healey's propeller off-design factor ε(n) on the ``…n`` terms, the crossflow-drag strip
sum and weight/buoyancy restoring. ``η̇ = J(η) ν`` with zyx Euler angles, and first-order actuator
lags ``(u_cmd − sat(x_act)) / T``.

The reference implementation whose state derivatives this module reproduces (to 1e-12, see
``tests/sim/test_npsauv2_reference.py``) is ``npsauv.m`` of the MSS toolbox (T. I. Fossen,
version of 2025-06-05). Three of its signs differ from the textbook rigid-body and strip-theory
signs; the vehicle file selects them with ``[conventions] signs`` (``"mss_npsauv_2025"``
reproduces the reference, ``"textbook"`` gives the signs that follow from ``m(ν̇ + ω×ν)`` and
``M = −x·Z``):

- heave: the rigid-body terms ``m(uq − vp − x_G pr − y_G qr + z_G(p²+q²))`` enter with a minus
  sign;
- pitch: the inertia coupling ``(I_z − I_x) pr`` enters with a minus sign;
- pitch crossflow moment: ``−(ρ/2) Σ x·drag·(w + xq)/U_cf`` instead of
  ``+(ρ/2) Σ x·drag·(w − xq)/U_cf`` (same q damping, opposite w coupling).

Parameters are a one-element numpy structured array whose record numba reads by field name
(``c = p[0]; c.Zq``); :func:`build_params` makes it from the validated vehicle file. (A bare
record scalar would do for the serial kernel, but numba's parallel batch loop cannot pass one.)

The compiled kernel assumes checked input: with ``Ct < −1`` (propeller turning against a
too-fast surge) ε has no real value and the kernel returns NaN. Python-level callers check
with :func:`check_input` first.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from subeps.sim.physics.saturation import clip
from subeps.sim.schema import F, Field

# --------------------------------------------------------------------------------------------
# Vehicle-file schema

_COEFFICIENTS = {
    "X": ("Xpp Xqq Xrr Xpr Xudot Xwq Xvp Xvr Xqds Xqdb2 Xrdr Xvv Xww Xvdr Xwds Xwdb2 Xdsds "
          "Xdrdr Xqdsn Xwdsn Xdsdsn"),
    "Y": "Ypdot Yrdot Ypq Yqr Yvdot Yp Yr Yvq Ywp Ywr Yv Yvw Ydr",
    "Z": "Zqdot Zpp Zpr Zrr Zwdot Zq Zvp Zvr Zw Zvv Zds Zdb2 Zqn Zwn Zdsn",
    "K": "Kpdot Krdot Kpq Kqr Kvdot Kp Kr Kvq Kwp Kwr Kv Kvw Kdb2 Kpn Kprop",
    "M": "Mqdot Mpp Mpr Mrr Mwdot Muq Mvp Mvr Muw Mvv Mds Mdb2 Mqn Mwn Mdsn",
    "N": "Npdot Nrdot Npq Nqr Nvdot Np Nr Nvq Nwp Nwr Nv Nvw Ndr Nprop",
}
COEFFICIENT_NAMES: tuple[str, ...] = tuple(n for s in _COEFFICIENTS.values() for n in s.split())

SIGN_CONVENTIONS = ("mss_npsauv_2025", "textbook")

SCHEMA: dict = {
    "name": Field("str"),
    "model": Field("str", choices=("npsauv",)),
    "description": Field("str"),
    "geometry": {
        "L": F("m", "hull length; the prime-system reference length", min=0.0),
    },
    "environment": {
        "rho": F("kg/m^3", "sea-water density", min=0.0),
        "g": F("m/s^2", "gravity", min=0.0),
    },
    "mass_properties": {
        "W": F("N", "weight", min=0.0),
        "B": F("N", "buoyancy", min=0.0),
        "r_G": Field("floats", length=3, unit="m", doc="centre of gravity (x, y, z)"),
        "r_B": Field("floats", length=3, unit="m", doc="centre of buoyancy (x, y, z)"),
        "Ix": F("kg m^2", min=0.0),
        "Iy": F("kg m^2", min=0.0),
        "Iz": F("kg m^2", min=0.0),
        "Ixy": F("kg m^2", "product of inertia, Healey & Lienard sign convention"),
        "Iyz": F("kg m^2", "product of inertia, Healey & Lienard sign convention"),
        "Ixz": F("kg m^2", "product of inertia, Healey & Lienard sign convention"),
    },
    "crossflow": {
        "C_dy": F("-", "lateral crossflow drag coefficient", min=0.0),
        "C_dz": F("-", "vertical crossflow drag coefficient", min=0.0),
        "height": F("m", "mean hull height seen by lateral crossflow", min=0.0),
        "width": F("m", "mean hull width seen by vertical crossflow", min=0.0),
        "n_stations": Field("int", unit="-", doc="strip stations from -L/2 to L/2, each weighted "
                            "by L/(n_stations-1)", min=2),
        "U_cf_min": F("m/s", "added to the local crossflow speed to avoid 0/0", min=0.0),
    },
    "actuators": {
        "surface_limit_deg": F("deg", "symmetric limit of rudder, stern and bow planes", min=0.0),
        "n_max_rpm": F("rpm", "symmetric propeller speed limit", min=0.0),
        "time_constant": F("s", "first-order lag of every actuator", min=1e-9),
    },
    "propulsion": {
        "Cd0": F("-", "hull drag coefficient balanced by thrust at the design advance ratio"),
        "k_prop": F("m/rad", "prop = k_prop * n / u (n in rad/s)"),
        "k_Ct": F("-", "Ct = k_Ct * L^2 * |prop| * prop / 2"),
        "u_min": F("m/s", "added to u in prop = k_prop*n/(u + u_min) to avoid 0/0", min=0.0),
    },
    "hydrodynamics": {name: F("-", "prime-system coefficient") for name in COEFFICIENT_NAMES},
    "conventions": {
        "signs": Field("str", choices=SIGN_CONVENTIONS,
                       doc="mss_npsauv_2025 reproduces MSS npsauv.m; textbook uses the rigid-body "
                           "and strip-theory signs (see sim/models/npsauv.py)"),
    },
}

_STATE_NAMES = ("u_mps", "v_mps", "w_mps", "p_radps", "q_radps", "r_radps",
                "x_m", "y_m", "z_m", "phi_rad", "theta_rad", "psi_rad",
                "delta_r_rad", "delta_s_rad", "delta_bp_rad", "delta_bs_rad", "n_rpm")
_INPUT_NAMES = ("delta_r_cmd_rad", "delta_s_cmd_rad", "delta_bp_cmd_rad", "delta_bs_cmd_rad",
                "n_cmd_rpm")
N_STATE = len(_STATE_NAMES)
N_INPUT = len(_INPUT_NAMES)


def state_names(values: dict | None = None) -> tuple[str, ...]:
    """u v w p q r (body), x y z φ θ ψ (NED, zyx Euler), actual δr δs δbp δbs (rad), n (rpm)."""
    return _STATE_NAMES


def input_names(values: dict | None = None) -> tuple[str, ...]:
    """Commanded δr δs δbp δbs (rad) and propeller speed n (rpm)."""
    return _INPUT_NAMES


# --------------------------------------------------------------------------------------------
# Parameters

_SCALARS = (
    "L", "rho", "g", "W", "B", "mass", "xG", "yG", "zG", "xB", "yB", "zB",
    "Ix", "Iy", "Iz", "Ixy", "Iyz", "Ixz",
    "r2", "r3", "r4", "r5",
    "surface_max", "n_max", "T_act",
    "Cd0", "k_prop", "k_Ct", "u_min", "Ct1",
    "Cdy_h", "Cdz_b", "dx_cf", "U_cf_min",
    "sign_heave_rb", "sign_pitch_pr", "sign_cf_pitch_w",
)


def _params_dtype(n_stations: int) -> np.dtype:
    fields = [(k, "f8") for k in _SCALARS + COEFFICIENT_NAMES]
    fields += [("x_stations", "f8", (n_stations,)), ("M", "f8", (6, 6)),
               ("M_chol", "f8", (6, 6))]
    return np.dtype(fields, align=True)


def mass_matrix(values: dict) -> np.ndarray:
    """M = M_RB + M_A (6×6, SI units) from validated vehicle-file values."""
    mp, h = values["mass_properties"], values["hydrodynamics"]
    L, rho = values["geometry"]["L"], values["environment"]["rho"]
    m = mp["W"] / values["environment"]["g"]
    xG, yG, zG = mp["r_G"]
    Ix, Iy, Iz, Ixy, Iyz, Ixz = (mp[k] for k in ("Ix", "Iy", "Iz", "Ixy", "Iyz", "Ixz"))
    M_RB = np.array([
        [m, 0.0, 0.0, 0.0, m * zG, -m * yG],
        [0.0, m, 0.0, -m * zG, 0.0, m * xG],
        [0.0, 0.0, m, m * yG, -m * xG, 0.0],
        [0.0, -m * zG, m * yG, Ix, -Ixy, -Ixz],
        [m * zG, 0.0, -m * xG, -Ixy, Iy, -Iyz],
        [-m * yG, m * xG, 0.0, -Ixz, -Iyz, Iz],
    ])
    # (row, column) -> acceleration derivative; row = force/moment, column = ν̇ component
    added = {(0, 0): "Xudot", (1, 1): "Yvdot", (1, 3): "Ypdot", (1, 5): "Yrdot",
             (2, 2): "Zwdot", (2, 4): "Zqdot", (3, 1): "Kvdot", (3, 3): "Kpdot",
             (3, 5): "Krdot", (4, 2): "Mwdot", (4, 4): "Mqdot", (5, 1): "Nvdot",
             (5, 3): "Npdot", (5, 5): "Nrdot"}
    r3 = 0.5 * rho * L**3
    M_A = np.zeros((6, 6))
    for (i, j), name in added.items():
        # prime scaling ½ρL³ times one L per rotational row and per rotational column
        M_A[i, j] = ((r3 * (L if i >= 3 else 1.0)) * -h[name]) * (L if j >= 3 else 1.0)
    return M_RB + M_A


def build_params(values: dict) -> np.ndarray:
    """Numba-readable parameters (one-element structured array) from validated values."""
    geo, env, mp = values["geometry"], values["environment"], values["mass_properties"]
    cf, act, pr = values["crossflow"], values["actuators"], values["propulsion"]
    L, rho = geo["L"], env["rho"]
    n_st = cf["n_stations"]
    params = np.zeros(1, dtype=_params_dtype(n_st))
    rec = params[0]  # a view: writing its fields fills params
    for name in COEFFICIENT_NAMES:
        rec[name] = values["hydrodynamics"][name]
    rec["L"], rec["rho"], rec["g"] = L, rho, env["g"]
    rec["W"], rec["B"] = mp["W"], mp["B"]
    rec["mass"] = mp["W"] / env["g"]
    rec["xG"], rec["yG"], rec["zG"] = mp["r_G"]
    rec["xB"], rec["yB"], rec["zB"] = mp["r_B"]
    for k in ("Ix", "Iy", "Iz", "Ixy", "Iyz", "Ixz"):
        rec[k] = mp[k]
    for k in (2, 3, 4, 5):
        rec[f"r{k}"] = 0.5 * rho * L**k
    rec["surface_max"] = act["surface_limit_deg"] * math.pi / 180.0
    rec["n_max"] = act["n_max_rpm"]
    rec["T_act"] = act["time_constant"]
    rec["Cd0"], rec["k_prop"], rec["k_Ct"] = pr["Cd0"], pr["k_prop"], pr["k_Ct"]
    rec["u_min"] = pr["u_min"]
    rec["Ct1"] = pr["k_Ct"] * L**2 / 2.0  # Ct at the design point prop = 1
    rec["Cdy_h"] = cf["C_dy"] * cf["height"]
    rec["Cdz_b"] = cf["C_dz"] * cf["width"]
    dx = L / (n_st - 1)
    rec["dx_cf"] = dx
    rec["U_cf_min"] = cf["U_cf_min"]
    # stations as an Octave colon range -L/2:dx:L/2 builds them (last one is the limit itself)
    x_st = np.array([-L / 2 + i * dx for i in range(n_st)])
    x_st[-1] = L / 2
    rec["x_stations"] = x_st
    mss = values["conventions"]["signs"] == "mss_npsauv_2025"
    rec["sign_heave_rb"] = -1.0 if mss else 1.0
    rec["sign_pitch_pr"] = -1.0 if mss else 1.0
    rec["sign_cf_pitch_w"] = 1.0 if mss else -1.0
    M = mass_matrix(values)
    rec["M"] = M
    rec["M_chol"] = np.linalg.cholesky(M)  # raises if M is not positive definite
    return params


# --------------------------------------------------------------------------------------------
# Force groups (compiled; also callable from Python for tracing)

@nb.njit(cache=True)
def _sign(x):
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@nb.njit(cache=True)
def propulsion(c, u, n_rpm):
    """Healey's propeller model: (prop, X_prop, Ct, ε) for ground surge u and actual n (rpm)."""
    n = n_rpm / 60.0 * 2.0 * math.pi
    prop = c.k_prop * n / (u + c.u_min)
    X_prop = c.Cd0 * (abs(prop) * prop - 1.0)
    Ct = c.k_Ct * c.L * c.L * abs(prop) * prop / 2.0
    # thrust-deduction factor; zero at the design point, -1 with the propeller stopped
    epsilon = -1.0 + _sign(n) / _sign(u + c.u_min) * (math.sqrt(Ct + 1.0) - 1.0) / (
        math.sqrt(c.Ct1 + 1.0) - 1.0 + c.u_min)
    return prop, X_prop, Ct, epsilon


@nb.njit(cache=True)
def tau_control(c, u, v, w, p, q, r, d_r, d_s, d_bp, d_bs, X_prop, epsilon):
    """Control-surface and propeller forces (u v w relative to the water)."""
    r2, r3, r4 = c.r2, c.r3, c.r4
    d_b = d_bp + d_bs  # both bow planes act through the per-plane "db2" coefficients
    X = (r3 * (c.Xrdr * u * r * d_r + (c.Xqds * d_s + c.Xqdb2 * d_b) * u * q)
         + r2 * (c.Xvdr * u * v * d_r + (c.Xwds * d_s + c.Xwdb2 * d_b) * u * w
                 + (c.Xdsds * d_s * d_s + c.Xdrdr * d_r * d_r) * u * u)
         + epsilon * (r3 * c.Xqdsn * u * q * d_s
                      + r2 * (c.Xwdsn * u * w * d_s + c.Xdsdsn * u * u * d_s * d_s))
         + r2 * u * u * X_prop)
    Y = r2 * c.Ydr * u * u * d_r
    Z = (r2 * u * u * (c.Zds * d_s + c.Zdb2 * d_b)
         + epsilon * (r3 * c.Zqn * u * q + r2 * (c.Zwn * u * w + c.Zdsn * u * u * d_s)))
    K = r3 * u * u * c.Kdb2 * d_b + epsilon * r4 * c.Kpn * u * p + r3 * u * u * u * c.Kprop
    M = (r3 * u * u * (c.Mds * d_s + c.Mdb2 * d_b)
         + epsilon * (r4 * c.Mqn * u * q + r3 * (c.Mwn * u * w + c.Mdsn * u * u * d_s)))
    N = r3 * u * u * (c.Ndr * d_r + c.Nprop)
    return X, Y, Z, K, M, N


@nb.njit(cache=True)
def tau_hydrodynamic(c, u, v, w, p, q, r):
    """Hull hydrodynamic forces plus the rigid-body velocity terms (u v w relative)."""
    r2, r3, r4, r5 = c.r2, c.r3, c.r4, c.r5
    m, xG, yG, zG = c.mass, c.xG, c.yG, c.zG
    Ix, Iy, Iz, Ixy, Iyz, Ixz = c.Ix, c.Iy, c.Iz, c.Ixy, c.Iyz, c.Ixz
    X = (r2 * (c.Xvv * v * v + c.Xww * w * w)
         + r3 * (c.Xvr * v * r + c.Xwq * w * q + c.Xvp * v * p)
         + r4 * (c.Xqq * q * q + c.Xrr * r * r + c.Xpr * p * r + c.Xpp * p * p)
         + m * (v * r - w * q + xG * (q * q + r * r) - yG * p * q - zG * p * r))
    Y = (r2 * (c.Yv * u * v + c.Yvw * v * w)
         + r3 * (c.Yp * u * p + c.Yr * u * r + c.Yvq * v * q + c.Ywp * w * p + c.Ywr * w * r)
         + r4 * (c.Ypq * p * q + c.Yqr * q * r)
         - m * (u * r - w * p + xG * p * q - yG * (p * p + r * r) + zG * q * r))
    Z = (r2 * (c.Zw * u * w + c.Zvv * v * v)
         + r3 * (c.Zq * u * q + c.Zvp * v * p + c.Zvr * v * r)
         + r4 * (c.Zpp * p * p + c.Zpr * p * r + c.Zrr * r * r)
         + c.sign_heave_rb * m * (u * q - v * p - xG * p * r - yG * q * r
                                  + zG * (p * p + q * q)))
    K = (r3 * (c.Kv * u * v + c.Kvw * v * w)
         + r4 * (c.Kp * u * p + c.Kr * u * r + c.Kvq * v * q + c.Kwp * w * p + c.Kwr * w * r)
         + r5 * (c.Kpq * p * q + c.Kqr * q * r)
         + (Iy - Iz) * q * r - Ixy * p * r + Iyz * (q * q - r * r) + Ixz * p * q
         - m * (yG * (v * p - u * q) - zG * (u * r - w * p)))
    M = (r3 * (c.Muw * u * w + c.Mvv * v * v)
         + r4 * (c.Muq * u * q + c.Mvp * v * p + c.Mvr * v * r)
         + r5 * (c.Mpp * p * p + c.Mpr * p * r + c.Mrr * r * r)
         + c.sign_pitch_pr * (Iz - Ix) * p * r + Ixy * q * r - Iyz * p * q
         - Ixz * (p * p - r * r)
         + m * (xG * (v * p - u * q) - zG * (w * q - v * r)))
    N = (r3 * (c.Nv * u * v + c.Nvw * v * w)
         + r4 * (c.Np * u * p + c.Nr * u * r + c.Nvq * v * q + c.Nwp * w * p + c.Nwr * w * r)
         + r5 * (c.Npq * p * q + c.Nqr * q * r)
         + (Ix - Iy) * p * q + Ixy * (p * p - q * q) + Iyz * p * r - Ixz * q * r
         - m * (xG * (u * r - w * p) - yG * (w * q - v * r)))
    return X, Y, Z, K, M, N


@nb.njit(cache=True)
def tau_crossflow(c, v, w, q, r):
    """Crossflow drag summed over the hull stations (v w relative)."""
    C_y = 0.0
    C_z = 0.0
    C_m = 0.0
    C_n = 0.0
    dx = c.dx_cf
    for x_L in c.x_stations:
        v_L = v + x_L * r  # local crossflow at station x_L
        w_L = w - x_L * q
        U_cf = math.sqrt(v_L * v_L + w_L * w_L) + c.U_cf_min
        drag = c.Cdy_h * v_L * v_L + c.Cdz_b * w_L * w_L
        C_y += dx * drag * v_L / U_cf
        C_z += dx * drag * w_L / U_cf
        C_m += dx * drag * (c.sign_cf_pitch_w * w + x_L * q) / U_cf * x_L
        C_n += dx * drag * v_L / U_cf * x_L
    k = c.rho / 2.0
    return 0.0, -k * C_y, -k * C_z, 0.0, -k * C_m, -k * C_n


@nb.njit(cache=True)
def tau_hydrostatic(c, phi, theta):
    """Weight and buoyancy restoring forces (depth-independent)."""
    sth, cth = math.sin(theta), math.cos(theta)
    sphi, cphi = math.sin(phi), math.cos(phi)
    W_B = c.W - c.B
    mx = c.xG * c.W - c.xB * c.B  # first moments of weight about buoyancy
    my = c.yG * c.W - c.yB * c.B
    mz = c.zG * c.W - c.zB * c.B
    return (-W_B * sth,
            W_B * cth * sphi,
            W_B * cth * cphi,
            my * cth * cphi - mz * cth * sphi,
            -mz * sth - mx * cth * cphi,
            mx * cth * sphi + my * sth)


@nb.njit(cache=True)
def _solve_mass(c, t0, t1, t2, t3, t4, t5, out):
    """out[0:6] = M⁻¹ τ by the Cholesky factor M = G Gᵀ."""
    G = c.M_chol
    out[0] = t0
    out[1] = t1
    out[2] = t2
    out[3] = t3
    out[4] = t4
    out[5] = t5
    for i in range(6):  # G y = τ
        s = out[i]
        for k in range(i):
            s -= G[i, k] * out[k]
        out[i] = s / G[i, i]
    for i in range(5, -1, -1):  # Gᵀ ν̇ = y
        s = out[i]
        for k in range(i + 1, 6):
            s -= G[k, i] * out[k]
        out[i] = s / G[i, i]


@nb.njit(cache=True)
def _derivative(x, ui, p, u_c, v_c, w_c, out):
    """ẋ with a current (u_c, v_c, w_c) in the body frame; used by the kernel with zero."""
    c = p[0]
    u, v, w, p, q, r = x[0], x[1], x[2], x[3], x[4], x[5]
    phi, theta, psi = x[9], x[10], x[11]
    u_r, v_r, w_r = u - u_c, v - v_c, w - w_c

    # forces see the saturated actuator states, never the commands
    d_r = clip(x[12], -c.surface_max, c.surface_max)
    d_s = clip(x[13], -c.surface_max, c.surface_max)
    d_bp = clip(x[14], -c.surface_max, c.surface_max)
    d_bs = clip(x[15], -c.surface_max, c.surface_max)
    n_rpm = clip(x[16], -c.n_max, c.n_max)

    # the propeller works against the ground surge speed u, not u_r (as in the reference)
    prop, X_prop, Ct, epsilon = propulsion(c, u, n_rpm)
    c0, c1, c2, c3, c4, c5 = tau_control(c, u_r, v_r, w_r, p, q, r, d_r, d_s, d_bp, d_bs,
                                         X_prop, epsilon)
    h0, h1, h2, h3, h4, h5 = tau_hydrodynamic(c, u_r, v_r, w_r, p, q, r)
    f0, f1, f2, f3, f4, f5 = tau_crossflow(c, v_r, w_r, q, r)
    g0, g1, g2, g3, g4, g5 = tau_hydrostatic(c, phi, theta)
    _solve_mass(c, c0 + h0 + f0 + g0, c1 + h1 + f1 + g1, c2 + h2 + f2 + g2,
                c3 + h3 + f3 + g3, c4 + h4 + f4 + g4, c5 + h5 + f5 + g5, out)
    out[0] += v_c * r  # d/dt of the body-frame current for a current fixed in NED
    out[1] -= u_c * r

    # kinematics η̇ = J(η) ν, zyx Euler angles, with the absolute velocities
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    spsi, cpsi = math.sin(psi), math.cos(psi)
    out[6] = cpsi * cth * u + (-spsi * cphi + cpsi * sth * sphi) * v + (
        spsi * sphi + cpsi * cphi * sth) * w
    out[7] = spsi * cth * u + (cpsi * cphi + sphi * sth * spsi) * v + (
        -cpsi * sphi + sth * spsi * cphi) * w
    out[8] = -sth * u + cth * sphi * v + cth * cphi * w
    out[9] = p + sphi * sth / cth * q + cphi * sth / cth * r
    out[10] = cphi * q - sphi * r
    out[11] = sphi / cth * q + cphi / cth * r

    T = c.T_act
    out[12] = (ui[0] - d_r) / T
    out[13] = (ui[1] - d_s) / T
    out[14] = (ui[2] - d_bp) / T
    out[15] = (ui[3] - d_bs) / T
    out[16] = (ui[4] - n_rpm) / T


@nb.njit(cache=True)
def derivative_kernel(x, u, p, out, scratch):
    """ẋ (17) into ``out`` for state x (17), input u (5), parameters p; no current.

    ``scratch`` is the integrator's work vector (unused: this model needs none).

    Assumes checked input (see :func:`check_input`): Ct ≥ −1, u ≠ −u_min, cos θ ≠ 0.
    """
    _derivative(x, u, p, 0.0, 0.0, 0.0, out)


# --------------------------------------------------------------------------------------------
# Python-level front ends

def _as_params(values_or_params) -> np.ndarray:
    if isinstance(values_or_params, dict):
        return build_params(values_or_params)
    return values_or_params


def record(params: np.ndarray) -> np.void:
    """The parameter record inside ``params`` (fields by name: ``record(p)["M"]``)."""
    return params[0]


def _vectors(x, ui) -> tuple[np.ndarray, np.ndarray]:
    x = np.ascontiguousarray(x, dtype=np.float64)
    ui = np.ascontiguousarray(ui, dtype=np.float64)
    if x.shape != (N_STATE,):
        raise ValueError(f"npsauv: state must have shape ({N_STATE},), got {x.shape}")
    if ui.shape != (N_INPUT,):
        raise ValueError(f"npsauv: input must have shape ({N_INPUT},), got {ui.shape}")
    return x, ui


def check_input(params, x, u) -> None:
    """Raise ValueError if the model has no real value at (x, u).

    The compiled kernel does not check; Python-level callers (``Vehicle.derivative``) call this.
    """
    c = record(params)
    x, u = _vectors(x, u)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
        raise ValueError("npsauv: state and input must be finite")
    if x[0] + c["u_min"] == 0.0:
        raise ValueError(f"npsauv: surge u = {x[0]!r} m/s makes u + u_min zero; the propeller "
                         "advance ratio prop = k_prop*n/(u + u_min) is undefined")
    if math.cos(x[10]) == 0.0:
        raise ValueError("npsauv: pitch θ = ±90° makes the Euler-angle kinematics singular")
    n_rpm = clip(x[16], -c["n_max"], c["n_max"])
    prop, _, Ct, _ = propulsion(c, x[0], n_rpm)
    if Ct < -1.0:
        raise ValueError(
            f"npsauv: propeller model undefined: Ct = {Ct:.6g} < -1 (n = {n_rpm:.6g} rpm "
            f"against surge u = {x[0]:.6g} m/s, advance ratio prop = {prop:.6g}); Healey's "
            "thrust factor ε needs sqrt(Ct + 1), so |prop| must stay below "
            f"{math.sqrt(2.0 / (c['k_Ct'] * c['L'] ** 2)):.6g} when n and u have opposite signs")


def current_in_body(Vc: float, betaVc: float, w_c: float, psi: float) -> tuple[float, float, float]:
    """Body-frame current (u_c, v_c, w_c): horizontal Vc towards βVc (NED), vertical w_c."""
    return Vc * math.cos(betaVc - psi), Vc * math.sin(betaVc - psi), float(w_c)


def derivative_with_current(values_or_params, x, ui, Vc: float, betaVc: float,
                            w_c: float = 0.0) -> np.ndarray:
    """ẋ with an ocean current: speed Vc (m/s), direction βVc (rad, NED), vertical w_c (m/s).

    Hydrodynamic forces use velocities relative to the water; rates, kinematics and the
    propeller's advance ratio use the absolute ones.
    """
    c = _as_params(values_or_params)
    x, ui = _vectors(x, ui)
    check_input(c, x, ui)
    u_c, v_c, w_c = current_in_body(Vc, betaVc, w_c, x[11])
    out = np.empty(N_STATE)
    _derivative(x, ui, c, u_c, v_c, w_c, out)
    return out


def forces_breakdown(params, x, ui, Vc: float = 0.0, betaVc: float = 0.0,
                     w_c: float = 0.0) -> dict:
    """The four τ vectors and the propeller quantities at (x, ui), for tracing mismatches."""
    c = record(_as_params(params))
    x, ui = _vectors(x, ui)
    u_c, v_c, w_c = current_in_body(Vc, betaVc, w_c, x[11])
    u, v, w, p, q, r = x[:6]
    u_r, v_r, w_r = u - u_c, v - v_c, w - w_c
    lim = np.array([c["surface_max"]] * 4 + [c["n_max"]])
    act = np.clip(x[12:17], -lim, lim)
    prop, X_prop, Ct, epsilon = propulsion(c, u, act[4])
    return {
        "U": math.sqrt(u * u + v * v + w * w),
        "prop": prop, "Xprop": X_prop, "Ct": Ct, "epsilon": epsilon,
        "u_actual_sat": act,
        "tau_control": np.array(tau_control(c, u_r, v_r, w_r, p, q, r, *act[:4],
                                            X_prop, epsilon)),
        "tau_hydrodynamic": np.array(tau_hydrodynamic(c, u_r, v_r, w_r, p, q, r)),
        "tau_crossflow": np.array(tau_crossflow(c, v_r, w_r, q, r)),
        "tau_hydrostatic": np.array(tau_hydrostatic(c, x[9], x[10])),
    }
