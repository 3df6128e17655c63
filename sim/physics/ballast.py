"""Main ballast tank (MBT) blowing and compartment flooding (REFERENCES.md §5).

MBT air: an HP bank (polytropic expansion) feeds the tank through a blow valve in choked or
subsonic orifice flow. The tank is open to the sea through large flood holes at its bottom, so
the tank air sits at the sea pressure of its air/water interface: the air volume follows the
air mass and the depth quasi-statically, which is what makes the rise accelerate as the air
expands. The holes' own resistance is neglected: at a full blow at 100 m about 60 kPa drives
10 m³/s through 1 m² of holes, a lag of ≈0.7 s and ≈5 % less air volume than assumed during
the blow (slightly optimistic); modelled as a state it would make RK4 stiff at dt = 0.05 s.
Air beyond the tank volume bubbles out of the holes (the tank is dry); the vent valve at the
top lets air out.

Flooding: an orifice of area A into a compartment whose trapped air is compressed
isothermally by the inflow, Q = C_d·A·√(2·Δp/ρ).
"""

from __future__ import annotations

import math

import numba as nb

GAMMA = 1.4
R_AIR = 287.05            # J/(kg·K)
CRIT_RATIO = (2.0 / (GAMMA + 1.0)) ** (GAMMA / (GAMMA - 1.0))   # 0.528
CHOKED_FACTOR = math.sqrt(GAMMA) * (2.0 / (GAMMA + 1.0)) ** ((GAMMA + 1.0) / (2.0 * (GAMMA - 1.0)))


@nb.njit(cache=True)
def sea_pressure(depth_m, rho, g, p_atm):
    """Absolute sea pressure (Pa) at a depth (m, positive down); atmospheric above the surface."""
    return p_atm + rho * g * max(depth_m, 0.0)


@nb.njit(cache=True)
def bank_state(m_bank, m_bank0, p_bank0, T_bank0, n_poly):
    """HP bank pressure (Pa) and temperature (K): p = p₀(m/m₀)ⁿ, T = T₀(p/p₀)^((n−1)/n)."""
    ratio = max(m_bank, 0.0) / m_bank0
    p = p_bank0 * ratio ** n_poly
    T = T_bank0 * ratio ** (n_poly - 1.0)
    return p, T


@nb.njit(cache=True)
def valve_mass_flow(CvA_m2, p_up, T_up, p_down):
    """Air mass flow (kg/s) through an orifice; choked when p_down/p_up ≤ 0.528.

    Returns (ṁ, choked). No reverse flow (the blow line has a check valve).
    """
    if p_up <= p_down or CvA_m2 <= 0.0:
        return 0.0, False
    ratio = p_down / p_up
    if ratio <= CRIT_RATIO:
        return CvA_m2 * p_up * CHOKED_FACTOR / math.sqrt(R_AIR * T_up), True
    term = ratio ** (2.0 / GAMMA) - ratio ** ((GAMMA + 1.0) / GAMMA)
    mdot = CvA_m2 * p_up * math.sqrt(2.0 * GAMMA / ((GAMMA - 1.0) * R_AIR * T_up) * max(term, 0.0))
    return mdot, False


@nb.njit(cache=True)
def tank_air_volume(m_air, T_sea, V_tank, height, x_t, z_bottom, z, sin_theta, cos_theta_cos_phi,
                    rho, g, p_atm):
    """Quasi-static tank air volume (m³) and pressure (Pa) for an air mass (kg).

    The air is at the sea pressure of its interface, whose depth depends on the water left in the
    tank; three fixed-point passes from the mid-tank guess solve that weak coupling (the map
    contracts by ≈ V·ρg·h/(p·V_tank): < 0.1 at depth, ≈0.4 near the surface, where three
    passes still land within 0.5 m³). Returns (V_air, p_air, dry) where
    dry means the air would fill more than the tank (the excess escapes).
    """
    cc = cos_theta_cos_phi
    z_ref = z - x_t * sin_theta
    if m_air <= 0.0:
        return 0.0, sea_pressure(z_ref + z_bottom * cc, rho, g, p_atm), False
    v = m_air * R_AIR * T_sea / sea_pressure(z_ref + (z_bottom - 0.5 * height) * cc, rho, g, p_atm)
    p = p_atm
    for _ in range(3):
        h_water = height * (1.0 - min(v, V_tank) / V_tank)
        p = sea_pressure(z_ref + (z_bottom - h_water) * cc, rho, g, p_atm)
        v = m_air * R_AIR * T_sea / p
    if v >= V_tank:
        p_dry = sea_pressure(z_ref + z_bottom * cc, rho, g, p_atm)
        return V_tank, p_dry, True
    return v, p, False


@nb.njit(cache=True)
def orifice_flow(CA_m2, dp_pa, rho, p_reg):
    """Water flow (m³/s) through an orifice, C·A·√(2|Δp|/ρ)·sign(Δp), smoothed over p_reg.

    The smoothing replaces √|Δp| by Δp/√(|Δp| + p_reg): identical for |Δp| ≫ p_reg, and finite
    slope at Δp = 0 so that a fixed-step integrator stays stable near equilibrium.
    """
    return CA_m2 * math.sqrt(2.0 / rho) * dp_pa / math.sqrt(abs(dp_pa) + p_reg)


@nb.njit(cache=True)
def compartment_pressure(V_flood, V_free, p_atm):
    """Isothermal compression of the compartment's air by the water let in (Pa)."""
    return p_atm * V_free / max(V_free - V_flood, 1e-6 * V_free)
