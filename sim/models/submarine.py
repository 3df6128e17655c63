"""The ``submarine`` model family: a 6-DOF Gertler–Hagen / Feldman submarine with a four-quadrant
propeller, main ballast tanks, flooding and actuator faults (DESIGN.md "The plant").

One readable ``dynamics`` in the form of the paper:

    M(x)·ν̇ = τ_RB(ν) + τ_hydro(ν, δ) + τ_crossflow(ν) + τ_restoring(η) + τ_prop

with the rigid-body terms of Gertler & Hagen (CG offsets and products of inertia, seed text
eq. 1), hydrodynamic forces in the prime system on L_ref, Feldman's crossflow-drag strip
integral, weight and buoyancy that follow the ballast and flooded water (and the hull's
emergence at the free surface, strip by strip), plus the actuator, shaft, MBT and flooding
states. Wave and free-surface hydrodynamics are not modelled: near the surface the model only
gets the hydrostatics right, which is enough to end a rise at the surface and to see a broach.
Body axes SNAME (x fwd, y stbd, z down); origin on the axis at
the SUBOFF reference point; all angles in rad, depth z positive down.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numba as nb
import numpy as np

from subeps.sim.physics.ballast import (
    R_AIR,
    bank_state,
    compartment_pressure,
    orifice_flow,
    sea_pressure,
    tank_air_volume,
    valve_mass_flow,
)
from subeps.sim.physics.kinematics import euler_kinematics
from subeps.sim.physics.linalg import solve6
from subeps.sim.physics.propeller import four_quadrant_thrust_torque, shaft_acceleration
from subeps.sim.physics.saturation import clip
from subeps.sim.schema import F, Field

# ---------------------------------------------------------------------------------------------
# Vehicle file schema
# ---------------------------------------------------------------------------------------------

_SURFACE = {
    "max_rad": F("rad", "mechanical limit", min=0.0),
    "rate_radps": F("rad/s", "slew rate limit", min=0.0),
    "tau_s": F("s", "first-order servo lag", min=1e-3),
    "stall_rad": F("rad", "deflection beyond which lift no longer grows", min=0.0),
    "X_dd": F("-", "prime drag coefficient X'_δδ"),
}

SCHEMA = {
    "name": Field("str"),
    "model": Field("str", choices=("submarine",)),
    "description": Field("str"),
    "environment": {
        "rho_kgpm3": F("kg/m³", min=900.0, max=1100.0),
        "nu_m2ps": F("m²/s", min=1e-7, max=1e-5),
        "g_mps2": F("m/s²", min=9.7, max=9.9),
        "p_atm_pa": F("Pa", min=0.0),
        "T_sea_K": F("K", min=260.0, max=320.0),
    },
    "geometry": {
        "L_oa_m": F("m", min=0.0),
        "L_ref_m": F("m", "reference length of the prime system", min=0.0),
        "D_max_m": F("m", min=0.0),
        "displacement_m3": F("m³", "submerged envelope volume incl. flooded MBTs", min=0.0),
        "x_B_m": F("m"),
        "z_B_m": F("m"),
        "wetted_area_m2": F("m²", min=0.0),
        "strip_dx_m": F("m", min=0.0),
        "strip_x_m": Field("floats", unit="m"),
        "strip_radius_m": Field("floats", unit="m"),
    },
    "mass": {
        "BG_m": F("m", "metacentric height BG (CG below CB) with MBTs flooded", min=0.0),
        "k_x_m": F("m", min=0.0), "k_y_m": F("m", min=0.0), "k_z_m": F("m", min=0.0),
        "I_xy_kgm2": F("kg·m²"), "I_xz_kgm2": F("kg·m²"), "I_yz_kgm2": F("kg·m²"),
    },
    "resistance": {"form_factor": F("-", min=0.0), "delta_CA": F("-"),
                   "sternway_factor": F("-", "resistance astern / ahead at equal speed",
                                        min=0.5)},
    "hydro": {k: F("-") for k in (
        "Z_w M_w Z_q M_q Z_wdot M_wdot Z_qdot M_qdot Z_ds M_ds Y_v N_v Y_r N_r K_v Y_vdot N_rdot "
        "Y_rdot N_vdot X_udot K_pdot K_p Y_p N_p X_wq X_vr X_qq X_rr X_ww X_vv").split()},
    "crossflow": {"C_d": F("-", min=0.0)},
    "stern_plane": dict(_SURFACE),
    "sail_plane": dict(_SURFACE, Z_db=F("-"), M_db=F("-"),
                       Z_w=F("-", "incidence lift of the sail planes, added to the hull's"),
                       M_w=F("-"), Z_q=F("-"), M_q=F("-")),
    "rudder": dict(_SURFACE, Y_dr=F("-"), N_dr=F("-")),
    "propeller": {
        "D_m": F("m", min=0.0), "x_m": F("m"),
        "wake_fraction": F("-", min=0.0, max=0.9), "thrust_deduction": F("-", min=0.0, max=0.9),
        "AT": Field("floats", length=21), "BT": Field("floats", length=21),
        "AQ": Field("floats", length=21), "BQ": Field("floats", length=21),
    },
    "shaft": {
        "I_kgm2": F("kg·m²", min=0.0), "Q_max_Nm": F("N·m", min=0.0), "P_max_W": F("W", min=0.0),
        "rpm_max": F("rpm", min=0.0), "Q_friction_Nm": F("N·m", min=0.0),
        "tau_governor_s": F("s", min=1e-3),
        "rpm_ramp_rpmps": F("rpm/s", "drive ramp rate of the speed reference", min=0.0),
    },
    "mbt": Field("tables", item={
        "name": Field("str"), "source": Field("str", required=False),
        "x_m": F("m"), "z_bottom_m": F("m"), "height_m": F("m", min=0.0),
        "volume_m3": F("m³", min=0.0), "bank_volume_m3": F("m³", min=0.0),
        "bank_pressure_pa": F("Pa", min=0.0), "bank_temperature_K": F("K", min=200.0),
        "polytropic_n": F("-", min=1.0, max=1.4), "valve_CvA_m2": F("m²", min=0.0),
        "vent_CA_m2": F("m²", min=0.0),
    }),
    "compartment": Field("tables", item={
        "name": Field("str"), "source": Field("str", required=False),
        "x_m": F("m"), "z_m": F("m"), "free_volume_m3": F("m³", min=0.0), "Cd": F("-", min=0.0),
    }),
    "limits": {
        "test_depth_m": F("m", min=0.0), "collapse_depth_m": F("m", min=0.0),
        "speed_max_kn": F("kn", min=0.0),
    },
    "sensors": {
        "depth_noise_m": F("m", min=0.0), "attitude_noise_rad": F("rad", min=0.0),
        "rate_noise_radps": F("rad/s", min=0.0), "speed_noise_mps": F("m/s", min=0.0),
        "actuator_noise_rad": F("rad", min=0.0), "rpm_noise": F("rpm", min=0.0),
        "dvl_noise_mps": F("m/s", "INS/DVL body velocity noise σ", min=0.0),
    },
    "numerics": {
        "orifice_smoothing_pa": F("Pa", "Δp over which the orifice law is smoothed", min=1.0),
        "air_escape_rate_ps": F("1/s", "rate at which air beyond a dry tank bubbles out",
                                min=0.0),
    },
}

# ---------------------------------------------------------------------------------------------
# State and input vectors
# ---------------------------------------------------------------------------------------------

BODY_STATES = ("u_mps", "v_mps", "w_mps", "p_radps", "q_radps", "r_radps",
               "x_m", "y_m", "z_m", "phi_rad", "theta_rad", "psi_rad",
               "stern_plane_rad", "sail_plane_rad", "rudder_rad", "shaft_rpm")
N_BODY = len(BODY_STATES)
COMMANDS = ("stern_plane_cmd_rad", "sail_plane_cmd_rad", "rudder_cmd_rad", "rpm_cmd")
JAMS = ("stern_plane_jammed", "stern_plane_jam_rad", "sail_plane_jammed", "sail_plane_jam_rad",
        "rudder_jammed", "rudder_jam_rad")


def state_names(values: dict) -> tuple[str, ...]:
    """Body, actuator and shaft states, then per MBT (bank air, tank air), per compartment."""
    names = list(BODY_STATES)
    for t in values["mbt"]:
        names += [f"bank_air_kg_{t['name']}", f"tank_air_kg_{t['name']}"]
    names += [f"flood_water_m3_{c['name']}" for c in values["compartment"]]
    return tuple(names)


def input_names(values: dict) -> tuple[str, ...]:
    """Commands, blow and vent valve openings (0..1) per MBT, jam faults, hole areas."""
    names = list(COMMANDS)
    names += [f"blow_{t['name']}" for t in values["mbt"]]
    names += [f"vent_{t['name']}" for t in values["mbt"]]
    names += list(JAMS)
    names += [f"hole_area_m2_{c['name']}" for c in values["compartment"]]
    return tuple(names)


# ---------------------------------------------------------------------------------------------
# Parameters handed to the compiled kernel
# ---------------------------------------------------------------------------------------------

COEFF_NAMES = (
    "rho g p_atm T_sea nu L S vol x_B z_B m_hull x_Gh y_Gh z_Gh Ixh Iyh Izh Ixy Ixz Iyz "
    "form_factor delta_CA C_d "
    "Z_w M_w Z_q M_q Z_wdot M_wdot Z_qdot M_qdot Z_ds M_ds Y_v N_v Y_r N_r K_v Y_vdot N_rdot "
    "Y_rdot N_vdot X_udot K_pdot K_p Y_p N_p X_wq X_vr X_qq X_rr X_ww X_vv "
    "s_max s_rate s_tau s_stall s_Xdd b_max b_rate b_tau b_stall b_Xdd Z_db M_db "
    "r_max r_rate r_tau r_stall r_Xdd Y_dr N_dr "
    "D_prop x_prop w_wake t_ded I_shaft Q_max P_max rpm_max Q_fric tau_gov rpm_ramp "
    "p_reg k_escape strip_r_max strip_x_max sternway_factor M_w_munk N_v_munk").split()
Coeffs = namedtuple("Coeffs", COEFF_NAMES)

# Columns of the MBT and compartment tables.
T_X, T_ZB, T_H, T_V, T_VB, T_PB0, T_TB0, T_N, T_CVA, T_VENT, T_MB0 = range(11)
C_X, C_Z, C_VFREE, C_CD = range(4)


def build_params(values: dict):
    """Turn validated vehicle values into the kernel's (coeffs, tanks, comps, strips, prop)."""
    env, geo, mass, hyd = values["environment"], values["geometry"], values["mass"], values["hydro"]
    rho, g = env["rho_kgpm3"], env["g_mps2"]
    vol = geo["displacement_m3"]
    tanks = np.array([[t["x_m"], t["z_bottom_m"], t["height_m"], t["volume_m3"],
                       t["bank_volume_m3"], t["bank_pressure_pa"], t["bank_temperature_K"],
                       t["polytropic_n"], t["valve_CvA_m2"], t["vent_CA_m2"],
                       t["bank_pressure_pa"] * t["bank_volume_m3"]
                       / (R_AIR * t["bank_temperature_K"])]
                      for t in values["mbt"]], dtype=np.float64).reshape(-1, 11)
    comps = np.array([[c["x_m"], c["z_m"], c["free_volume_m3"], c["Cd"]]
                      for c in values["compartment"]], dtype=np.float64).reshape(-1, 4)
    if len(geo["strip_x_m"]) != len(geo["strip_radius_m"]):
        raise ValueError(f"{values['name']}: geometry.strip_x_m and strip_radius_m "
                         "differ in length")
    # rows x, r, dx (structure of arrays: the crossflow loop vectorises over strips)
    strips = np.array([geo["strip_x_m"], geo["strip_radius_m"],
                       np.full(len(geo["strip_x_m"]), geo["strip_dx_m"])], dtype=np.float64)

    # Neutral and level with the MBTs flooded: total CG directly below CB by BG.
    m_total = rho * vol
    x_G, z_G = geo["x_B_m"], geo["z_B_m"] + mass["BG_m"]
    tank_mass = rho * tanks[:, T_V]
    tank_zc = tanks[:, T_ZB] - 0.5 * tanks[:, T_H]
    m_hull = m_total - tank_mass.sum()
    x_Gh = (m_total * x_G - (tank_mass * tanks[:, T_X]).sum()) / m_hull
    z_Gh = (m_total * z_G - (tank_mass * tank_zc).sum()) / m_hull
    # Inertia about the origin of the full boat, less the tank water as point masses.
    Ix = m_total * (mass["k_x_m"] ** 2 + z_G ** 2)
    Iy = m_total * (mass["k_y_m"] ** 2 + x_G ** 2 + z_G ** 2)
    Iz = m_total * (mass["k_z_m"] ** 2 + x_G ** 2)
    Ixh = Ix - (tank_mass * tank_zc ** 2).sum()
    Iyh = Iy - (tank_mass * (tanks[:, T_X] ** 2 + tank_zc ** 2)).sum()
    Izh = Iz - (tank_mass * tanks[:, T_X] ** 2).sum()

    sp, bp, rd = values["stern_plane"], values["sail_plane"], values["rudder"]
    pr, sh, num = values["propeller"], values["shaft"], values["numerics"]
    c = Coeffs(
        rho=rho, g=g, p_atm=env["p_atm_pa"], T_sea=env["T_sea_K"], nu=env["nu_m2ps"],
        L=geo["L_ref_m"], S=geo["wetted_area_m2"], vol=vol, x_B=geo["x_B_m"], z_B=geo["z_B_m"],
        m_hull=m_hull, x_Gh=x_Gh, y_Gh=0.0, z_Gh=z_Gh, Ixh=Ixh, Iyh=Iyh, Izh=Izh,
        Ixy=mass["I_xy_kgm2"], Iyz=mass["I_yz_kgm2"],
        Ixz=mass["I_xz_kgm2"] - float((tank_mass * tanks[:, T_X] * tank_zc).sum()),
        form_factor=values["resistance"]["form_factor"], delta_CA=values["resistance"]["delta_CA"],
        C_d=values["crossflow"]["C_d"],
        **{k: hyd[k] for k in SCHEMA["hydro"] if k not in ("Z_w", "M_w", "Z_q", "M_q")},
        # the SUBOFF set has no sail planes: their incidence lift is added to the hull's
        Z_w=hyd["Z_w"] + bp["Z_w"], M_w=hyd["M_w"] + bp["M_w"],
        Z_q=hyd["Z_q"] + bp["Z_q"], M_q=hyd["M_q"] + bp["M_q"],
        s_max=sp["max_rad"], s_rate=sp["rate_radps"], s_tau=sp["tau_s"], s_stall=sp["stall_rad"],
        s_Xdd=sp["X_dd"],
        b_max=bp["max_rad"], b_rate=bp["rate_radps"], b_tau=bp["tau_s"], b_stall=bp["stall_rad"],
        b_Xdd=bp["X_dd"], Z_db=bp["Z_db"], M_db=bp["M_db"],
        r_max=rd["max_rad"], r_rate=rd["rate_radps"], r_tau=rd["tau_s"], r_stall=rd["stall_rad"],
        r_Xdd=rd["X_dd"], Y_dr=rd["Y_dr"], N_dr=rd["N_dr"],
        D_prop=pr["D_m"], x_prop=pr["x_m"], w_wake=pr["wake_fraction"],
        t_ded=pr["thrust_deduction"],
        I_shaft=sh["I_kgm2"], Q_max=sh["Q_max_Nm"], P_max=sh["P_max_W"], rpm_max=sh["rpm_max"],
        Q_fric=sh["Q_friction_Nm"], tau_gov=sh["tau_governor_s"], rpm_ramp=sh["rpm_ramp_rpmps"],
        p_reg=num["orifice_smoothing_pa"], k_escape=num["air_escape_rate_ps"],
        strip_r_max=float(np.max(strips[1])), strip_x_max=float(np.max(np.abs(strips[0]))),
        sternway_factor=values["resistance"]["sternway_factor"],
        # slender-body Munk moment derivatives (inviscid: they follow u, also in sternway)
        M_w_munk=-(hyd["Z_wdot"] - hyd["X_udot"]), N_v_munk=hyd["Y_vdot"] - hyd["X_udot"],
    )
    c = Coeffs(*(float(v) for v in c))
    prop = np.array([pr["AT"], pr["BT"], pr["AQ"], pr["BQ"]], dtype=np.float64)
    return (c, tanks, comps, np.ascontiguousarray(strips), prop)


# ---------------------------------------------------------------------------------------------
# Component models
# ---------------------------------------------------------------------------------------------

@nb.njit(cache=True, inline="always")
def servo_rate(delta, cmd, jammed, jam_angle, max_rad, rate, tau):
    """Position-limited, rate-limited first-order servo; a jam drives it to the jam angle."""
    target = jam_angle if jammed > 0.5 else cmd
    target = clip(target, -max_rad, max_rad)
    return clip((target - delta) / tau, -rate, rate)


@nb.njit(cache=True, inline="always")
def stalled(delta, stall):
    """Effective plane angle: lift grows linearly up to the stall angle, then holds."""
    return clip(delta, -stall, stall)


@nb.njit(cache=True, inline="always")
def add_point_mass(m, mx, mz, Ix, Iy, Iz, Ixz, w, x, z):
    """The mass properties (m, m·x_G, m·z_G, I_x, I_y, I_z, I_xz) with a point mass ``w`` at
    body (x, 0, z) added: the water in a tank or a flooded compartment."""
    return (m + w, mx + w * x, mz + w * z, Ix + w * z * z, Iy + w * (x * x + z * z),
            Iz + w * x * x, Ixz + w * x * z)


@nb.njit(cache=True, fastmath={"reassoc", "contract"})
def crossflow_forces(v, w, q, r, strips, rho, C_d):
    """Feldman crossflow-drag strip integral: (Y, Z, M, N) in N and N·m.

    Each strip of length dx at x sees the local crossflow (v + x·r, w − x·q) and a drag
    ½ρ·C_d·2r(x)·dx·|V_cf|·V_cf opposing it.
    """
    Y = 0.0
    Z = 0.0
    M = 0.0
    N = 0.0
    xs, rs, dxs = strips[0], strips[1], strips[2]
    for i in range(xs.shape[0]):
        x = xs[i]
        v_l = v + x * r
        w_l = w - x * q
        U_cf = math.sqrt(v_l * v_l + w_l * w_l)
        f = 0.5 * rho * C_d * 2.0 * rs[i] * dxs[i] * U_cf
        Y -= f * v_l
        Z -= f * w_l
        M += f * w_l * x
        N -= f * v_l * x
    return Y, Z, M, N


@nb.njit(cache=True)
def hull_submergence(z, sth, strips, r_max, x_max):
    """Submerged fraction of the hull volume and the x shift of its centroid near the surface.

    Each strip is a circle of radius r whose centre is at depth z − x·sinθ; the part below the
    free surface is a circular segment. Returns (1, 0) when the whole hull is under water
    (r_max, x_max: the largest strip radius and |x|, a quick test for that).
    """
    if z - x_max * abs(sth) > r_max:
        return 1.0, 0.0
    v_full = 0.0
    m_full = 0.0
    v_sub = 0.0
    m_sub = 0.0
    for i in range(strips.shape[1]):
        x, r, dx = strips[0, i], strips[1, i], strips[2, i]
        a_full = math.pi * r * r
        d = z - x * sth
        if d >= r:
            a = a_full
        elif d <= -r:
            a = 0.0
        else:
            h = r + d
            a = r * r * math.acos((r - h) / r) - (r - h) * math.sqrt(max(2.0 * r * h - h * h, 0.0))
        v_full += a_full * dx
        m_full += a_full * dx * x
        v_sub += a * dx
        m_sub += a * dx * x
    if v_sub <= 0.0:
        return 0.0, 0.0
    return v_sub / v_full, m_sub / v_sub - m_full / v_full


@nb.njit(cache=True)
def resistance_coefficient(u_abs, c):
    """C_T = (1 + k)·C_F,ITTC57(Re) + ΔC_A on the wetted area."""
    re = max(u_abs * c.L / c.nu, 1.0e5)
    lg = math.log10(re) - 2.0
    return (1.0 + c.form_factor) * 0.075 / (lg * lg) + c.delta_CA


# ---------------------------------------------------------------------------------------------
# The dynamics
# ---------------------------------------------------------------------------------------------

@nb.njit(cache=True)
def dynamics(x, ui, p, out, scratch):
    """ẋ = f(x, u): write the state derivative into ``out`` (see state_names/input_names).

    ``scratch`` (≥ 48 floats) holds the mass matrix and right-hand side, so nothing allocates.
    """
    c, tanks, comps, strips, prop = p
    n_t = tanks.shape[0]
    n_c = comps.shape[0]
    u, v, w, pp, q, r = x[0], x[1], x[2], x[3], x[4], x[5]
    z, phi, theta, psi = x[8], x[9], x[10], x[11]
    d_s, d_b, d_r, rpm = x[12], x[13], x[14], x[15]
    rho, g, L = c.rho, c.g, c.L
    i_blow = 4
    i_vent = 4 + n_t
    i_jam = 4 + 2 * n_t
    i_hole = i_jam + 6

    # --- actuators and shaft ------------------------------------------------------------
    out[12] = servo_rate(d_s, ui[0], ui[i_jam], ui[i_jam + 1], c.s_max, c.s_rate, c.s_tau)
    out[13] = servo_rate(d_b, ui[1], ui[i_jam + 2], ui[i_jam + 3], c.b_max, c.b_rate, c.b_tau)
    out[14] = servo_rate(d_r, ui[2], ui[i_jam + 4], ui[i_jam + 5], c.r_max, c.r_rate, c.r_tau)
    n_rps = rpm / 60.0
    n_cmd = clip(ui[3], -c.rpm_max, c.rpm_max) / 60.0
    # wake and thrust deduction describe a propeller behind a hull making headway
    w_wake = c.w_wake if u > 0.0 else 0.0
    t_ded = c.t_ded if u > 0.0 else 0.0
    T, Q, _beta = four_quadrant_thrust_torque((1.0 - w_wake) * u, n_rps, c.D_prop, rho,
                                              prop[0], prop[1], prop[2], prop[3])
    ndot, Q_motor = shaft_acceleration(n_rps, n_cmd, Q, c.I_shaft, c.Q_max, c.P_max, c.Q_fric,
                                   c.tau_gov, c.rpm_ramp / 60.0)
    out[15] = 60.0 * ndot

    # --- ballast tanks and flooding: mass, CG and inertia of the water on board --------
    m = c.m_hull
    mx = c.m_hull * c.x_Gh
    mz = c.m_hull * c.z_Gh
    Ix, Iy, Iz = c.Ixh, c.Iyh, c.Izh
    Ixy, Ixz, Iyz = c.Ixy, c.Ixz, c.Iyz
    sth, cth = math.sin(theta), math.cos(theta)
    sphi, cphi = math.sin(phi), math.cos(phi)
    cc = cth * cphi
    for k in range(n_t):
        xt, zb, h, V = tanks[k, T_X], tanks[k, T_ZB], tanks[k, T_H], tanks[k, T_V]
        m_bank = x[N_BODY + 2 * k]
        m_air = x[N_BODY + 2 * k + 1]
        V_air, p_air, dry = tank_air_volume(m_air, c.T_sea, V, h, xt, zb, z, sth, cc, rho, g,
                                            c.p_atm)
        blow = clip(ui[i_blow + k], 0.0, 1.0)
        mdot_blow = 0.0
        if blow > 0.0:
            p_b, T_b = bank_state(m_bank, tanks[k, T_MB0], tanks[k, T_PB0], tanks[k, T_TB0],
                                  tanks[k, T_N])
            mdot_blow, _ch = valve_mass_flow(tanks[k, T_CVA] * blow, p_b, T_b, p_air)
        # vent at the tank top: air column head drives it out
        h_air = h * V_air / V if V > 0.0 else 0.0
        rho_air = p_air / (R_AIR * c.T_sea)
        dp_vent = rho * g * h_air * max(cc, 0.0)
        vent = clip(ui[i_vent + k], 0.0, 1.0)
        mdot_vent = (tanks[k, T_VENT] * vent * math.sqrt(2.0 * rho_air * dp_vent)
                     if (m_air > 0.0 and vent > 0.0) else 0.0)
        mdot_escape = 0.0
        if dry:
            m_cap = p_air * V / (R_AIR * c.T_sea)
            mdot_escape = c.k_escape * max(m_air - m_cap, 0.0)
        out[N_BODY + 2 * k] = -mdot_blow
        out[N_BODY + 2 * k + 1] = mdot_blow - mdot_vent - mdot_escape
        V_water = V - V_air
        zw = zb - 0.5 * h * V_water / V if V > 0.0 else zb
        m, mx, mz, Ix, Iy, Iz, Ixz = add_point_mass(m, mx, mz, Ix, Iy, Iz, Ixz, rho * V_water,
                                                    xt, zw)
    for k in range(n_c):
        xc, zc, V_free, Cd = comps[k, C_X], comps[k, C_Z], comps[k, C_VFREE], comps[k, C_CD]
        V_f = x[N_BODY + 2 * n_t + k]
        area = max(ui[i_hole + k], 0.0)
        dp = (sea_pressure(z - xc * sth + zc * cc, rho, g, c.p_atm)
              - compartment_pressure(V_f, V_free, c.p_atm))
        out[N_BODY + 2 * n_t + k] = orifice_flow(Cd * area, dp, rho, c.p_reg) if area > 0 else 0.0
        m, mx, mz, Ix, Iy, Iz, Ixz = add_point_mass(m, mx, mz, Ix, Iy, Iz, Ixz, rho * V_f, xc,
                                                    zc)
    x_G = mx / m
    y_G = 0.0
    z_G = mz / m

    # --- hydrodynamic forces (Gertler–Hagen, prime system) --------------------------------
    q2 = 0.5 * rho * L * L
    q3 = q2 * L
    q4 = q3 * L
    q5 = q4 * L
    uu = u * abs(u)
    ds_e = stalled(d_s, c.s_stall)
    db_e = stalled(d_b, c.b_stall)
    dr_e = stalled(d_r, c.r_stall)
    X_res = (-0.5 * rho * c.S * resistance_coefficient(abs(u), c) * uu
             * (1.0 if u >= 0.0 else c.sternway_factor))
    X_h = (q4 * (c.X_qq * q * q + c.X_rr * r * r) + q3 * (c.X_wq * w * q + c.X_vr * v * r)
           + q2 * (c.X_vv * v * v + c.X_ww * w * w)
           + q2 * uu * (c.s_Xdd * ds_e * ds_e + c.b_Xdd * db_e * db_e + c.r_Xdd * dr_e * dr_e)
           + X_res)
    # Captive-model derivatives describe headway. In sternway the pure damping terms keep their
    # dissipative sign (|u|); in M_w and N_v the inviscid Munk part follows u and the fins'
    # remainder |u| (astern the fins lead: the Munk moment is no longer offset); the coupling
    # terms Z_q, Y_r and the plane lift follow the flow direction (u, u|u|).
    ua = abs(u)
    Y_h = q3 * (c.Y_r * u * r + c.Y_p * u * pp) + q2 * c.Y_v * ua * v + q2 * c.Y_dr * uu * dr_e
    Z_h = q3 * c.Z_q * u * q + q2 * c.Z_w * ua * w + q2 * uu * (c.Z_ds * ds_e + c.Z_db * db_e)
    K_h = q4 * c.K_p * ua * pp + q3 * c.K_v * u * v
    M_h = (q4 * c.M_q * ua * q + q3 * (c.M_w_munk * u + (c.M_w - c.M_w_munk) * ua) * w
           + q3 * uu * (c.M_ds * ds_e + c.M_db * db_e))
    N_h = (q4 * (c.N_r * ua * r + c.N_p * u * pp)
           + q3 * (c.N_v_munk * u + (c.N_v - c.N_v_munk) * ua) * v + q3 * c.N_dr * uu * dr_e)
    Y_cf, Z_cf, M_cf, N_cf = crossflow_forces(v, w, q, r, strips, rho, c.C_d)

    # --- propeller ----------------------------------------------------------------------
    X_p = (1.0 - t_ded) * T
    K_p = -Q_motor              # the motor's reaction on the hull

    # --- weight and buoyancy --------------------------------------------------------------
    W = m * g
    frac, dx_B = hull_submergence(z, sth, strips, c.strip_r_max, c.strip_x_max)
    B = rho * g * c.vol * frac
    x_B = c.x_B + dx_B
    X_g = -(W - B) * sth
    Y_g = (W - B) * cth * sphi
    Z_g = (W - B) * cc
    K_g = (y_G * W) * cc - (z_G * W - c.z_B * B) * cth * sphi
    M_g = -(z_G * W - c.z_B * B) * sth - (x_G * W - x_B * B) * cc
    N_g = (x_G * W - x_B * B) * cth * sphi + (y_G * W) * sth

    # --- rigid-body velocity terms, moved to the right-hand side (seed text eq. 1) ----------
    A = scratch[:36].reshape((6, 6))
    f = scratch[36:42]
    nu_dot = scratch[42:48]
    f[0] = X_h + X_p + X_g + m * (v * r - w * q + x_G * (q * q + r * r) - y_G * pp * q
                                  - z_G * pp * r)
    f[1] = Y_h + Y_cf + Y_g + m * (w * pp - u * r + y_G * (r * r + pp * pp) - z_G * q * r
                                   - x_G * q * pp)
    f[2] = Z_h + Z_cf + Z_g + m * (u * q - v * pp + z_G * (pp * pp + q * q) - x_G * r * pp
                                   - y_G * r * q)
    f[3] = K_h + K_p + K_g - ((Iz - Iy) * q * r - Ixz * pp * q + Iyz * (r * r - q * q)
                              + Ixy * pp * r + m * (y_G * (-u * q + v * pp)
                                                    - z_G * (-w * pp + u * r)))
    f[4] = M_h + M_cf + M_g - ((Ix - Iz) * r * pp - Ixy * q * r + Ixz * (pp * pp - r * r)
                               + Iyz * q * pp + m * (z_G * (-v * r + w * q)
                                                     - x_G * (-u * q + v * pp)))
    f[5] = N_h + N_cf + N_g - ((Iy - Ix) * pp * q - Iyz * r * pp + Ixy * (q * q - pp * pp)
                               + Ixz * r * q + m * (x_G * (-w * pp + u * r)
                                                    - y_G * (-v * r + w * q)))

    # --- mass matrix: rigid body plus hydrodynamic added mass -----------------------------
    A[:, :] = 0.0
    A[0, 0] = m - q3 * c.X_udot
    A[0, 4] = m * z_G
    A[0, 5] = -m * y_G
    A[1, 1] = m - q3 * c.Y_vdot
    A[1, 3] = -m * z_G
    A[1, 5] = m * x_G - q4 * c.Y_rdot
    A[2, 2] = m - q3 * c.Z_wdot
    A[2, 3] = m * y_G
    A[2, 4] = -m * x_G - q4 * c.Z_qdot
    A[3, 1] = -m * z_G
    A[3, 2] = m * y_G
    A[3, 3] = Ix - q5 * c.K_pdot
    A[3, 4] = -Ixy
    A[3, 5] = -Ixz
    A[4, 0] = m * z_G
    A[4, 2] = -m * x_G - q4 * c.M_wdot
    A[4, 3] = -Ixy
    A[4, 4] = Iy - q5 * c.M_qdot
    A[4, 5] = -Iyz
    A[5, 0] = -m * y_G
    A[5, 1] = m * x_G - q4 * c.N_vdot
    A[5, 3] = -Ixz
    A[5, 4] = -Iyz
    A[5, 5] = Iz - q5 * c.N_rdot
    solve6(A, f, nu_dot)
    for i in range(6):
        out[i] = nu_dot[i]

    # --- kinematics -----------------------------------------------------------------------
    kin = euler_kinematics(u, v, w, pp, q, r, cphi, sphi, cth, sth, math.cos(psi), math.sin(psi))
    for i in range(6):
        out[6 + i] = kin[i]


derivative_kernel = dynamics


def initial_state(vehicle, depth_m: float = 100.0, speed_mps: float = 0.0) -> np.ndarray:
    """Level at depth, HP banks charged, MBTs flooded, nothing flooded, planes at zero."""
    x = np.zeros(len(vehicle.state_names))
    x[0] = speed_mps
    x[8] = depth_m
    tanks = vehicle.params[1]
    for k in range(tanks.shape[0]):
        x[N_BODY + 2 * k] = tanks[k, T_MB0]
    return x


def tank_status(params, x: np.ndarray, ui: np.ndarray) -> list[dict]:
    """Per MBT: bank and tank pressures, air volume, blow-valve flow and regime, dry flag.

    The same component functions as the kernel, evaluated at (x, u) for reports and tests.
    """
    c, tanks = params[0], params[1]
    n_t = tanks.shape[0]
    z, phi, theta = float(x[8]), float(x[9]), float(x[10])
    sth, cc = math.sin(theta), math.cos(theta) * math.cos(phi)
    out = []
    for k in range(n_t):
        m_bank, m_air = float(x[N_BODY + 2 * k]), float(x[N_BODY + 2 * k + 1])
        V_air, p_air, dry = tank_air_volume(m_air, c.T_sea, tanks[k, T_V], tanks[k, T_H],
                                            tanks[k, T_X], tanks[k, T_ZB], z, sth, cc,
                                            c.rho, c.g, c.p_atm)
        p_b, T_b = bank_state(m_bank, tanks[k, T_MB0], tanks[k, T_PB0], tanks[k, T_TB0],
                              tanks[k, T_N])
        blow = clip(float(ui[4 + k]), 0.0, 1.0)
        mdot, choked = valve_mass_flow(tanks[k, T_CVA] * blow, p_b, T_b, p_air)
        out.append({"bank_pressure_pa": p_b, "bank_temperature_K": T_b,
                    "tank_pressure_pa": p_air, "air_volume_m3": V_air,
                    "water_volume_m3": tanks[k, T_V] - V_air, "blow_mass_flow_kgps": mdot,
                    "choked": bool(choked and mdot > 0.0), "dry": bool(dry)})
    return out
