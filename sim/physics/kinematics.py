"""Euler-angle (zyx) kinematics η̇ = J(η)·ν (Fossen 2021, eq. 2.53)."""

from __future__ import annotations

import numba as nb


@nb.njit(cache=True, inline="always")
def euler_kinematics(u, v, w, p, q, r, cphi, sphi, cth, sth, cpsi, spsi):
    """Return (ẋ, ẏ, ż, φ̇, θ̇, ψ̇): NED position rates (m/s) and Euler-angle rates (rad/s).

    Takes the cosines and sines of φ, θ, ψ, which the caller has already computed. The Euler
    rates are singular at θ = ±90°; cos θ is held at least 1e-9 away from zero so a vertical
    dive (which the SOE counts as lost long before) gives large numbers, not inf or NaN.
    """
    if abs(cth) < 1e-9:
        cth = 1e-9 if cth >= 0.0 else -1e-9
    xdot = (cpsi * cth * u + (cpsi * sth * sphi - spsi * cphi) * v
            + (cpsi * sth * cphi + spsi * sphi) * w)
    ydot = (spsi * cth * u + (spsi * sth * sphi + cpsi * cphi) * v
            + (spsi * sth * cphi - cpsi * sphi) * w)
    zdot = -sth * u + cth * sphi * v + cth * cphi * w
    phidot = p + (q * sphi + r * cphi) * sth / cth
    thetadot = q * cphi - r * sphi
    psidot = (q * sphi + r * cphi) / cth
    return xdot, ydot, zdot, phidot, thetadot, psidot
