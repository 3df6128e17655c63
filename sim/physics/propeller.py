"""Four-quadrant propeller (Smogeli 2006 / MarPowSim) and shaft with a speed governor.

Thrust and torque are Fourier series in the advance angle β = atan2(V_a, 0.7·π·n·D), so they are
defined and continuous in all four quadrants (ahead, crash-back, astern, backing with headway),
which a crash stop passes through. REFERENCES.md §4.
"""

from __future__ import annotations

import math

import numba as nb


@nb.njit(cache=True)
def fourier_pair(AT, BT, AQ, BQ, beta):
    """(Σ A_T,k·cos kβ + B_T,k·sin kβ, Σ A_Q,k·cos kβ + B_Q,k·sin kβ) in one pass.

    cos kβ and sin kβ come from the angle-addition recurrence, shared by both series.
    """
    c1 = math.cos(beta)
    s1 = math.sin(beta)
    ck, sk = 1.0, 0.0
    ct = 0.0
    cq = 0.0
    for k in range(AT.shape[0]):
        ct += AT[k] * ck + BT[k] * sk
        cq += AQ[k] * ck + BQ[k] * sk
        ck, sk = ck * c1 - sk * s1, sk * c1 + ck * s1
    return ct, cq


@nb.njit(cache=True)
def four_quadrant_thrust_torque(V_a_mps, n_rps, D_m, rho, AT, BT, AQ, BQ):
    """Return (T [N], Q [N·m], β [rad]) for advance speed V_a and shaft speed n.

    T = ½ρ·C_T*(β)·V_r²·(π/4)·D², Q = ½ρ·C_Q*(β)·V_r²·(π/4)·D³, V_r² = V_a² + (0.7πnD)².
    """
    vt = 0.7 * math.pi * n_rps * D_m
    vr2 = V_a_mps * V_a_mps + vt * vt
    beta = math.atan2(V_a_mps, vt)
    ct, cq = fourier_pair(AT, BT, AQ, BQ, beta)
    disc = 0.25 * math.pi * D_m * D_m
    T = 0.5 * rho * ct * vr2 * disc
    Q = 0.5 * rho * cq * vr2 * disc * D_m
    return T, Q, beta


@nb.njit(cache=True)
def shaft_acceleration(n_rps, n_cmd_rps, Q_prop, I_kgm2, Q_max, P_max, Q_fric, tau_gov,
                       ramp_rps2):
    """ṅ (rev/s²) from 2π·I·ṅ = Q_motor − Q − Q_friction with a torque- and power-limited drive.

    The drive regulates speed: it supplies the measured load torque plus 2π·I·ṅ_ref with
    ṅ_ref = (n_cmd − n)/τ limited to the drive's ramp rate, then clips to |Q_motor| ≤ Q_max and
    |Q_motor·2πn| ≤ P_max. Friction is smoothed through zero.
    """
    q_f = Q_fric * math.tanh(n_rps / 0.05)
    n_dot_ref = (n_cmd_rps - n_rps) / tau_gov
    if n_dot_ref > ramp_rps2:
        n_dot_ref = ramp_rps2
    elif n_dot_ref < -ramp_rps2:
        n_dot_ref = -ramp_rps2
    q_m = Q_prop + q_f + 2.0 * math.pi * I_kgm2 * n_dot_ref
    q_lim = Q_max
    omega = 2.0 * math.pi * abs(n_rps)
    if omega * q_lim > P_max:
        q_lim = P_max / omega
    if q_m > q_lim:
        q_m = q_lim
    elif q_m < -q_lim:
        q_m = -q_lim
    return (q_m - Q_prop - q_f) / (2.0 * math.pi * I_kgm2), q_m
