"""Navigation estimate: depth, depth rate and heave velocity from the boat's own sensors.

The firmware is not told the depth rate: it estimates it. Kinematics (NED, z down):

    ż = −u·sinθ + c,    c = v·cosθ·sinφ + w·cosθ·cosφ,

with u the log speed and θ, φ the INS attitude; c, the vertical share of the sway and heave
velocities, changes slowly (the heave acceleration of a 70 m boat is a few cm/s²). A Kalman
filter on x = (z, c, b) estimates it from

* the depth gauge, z_m = z + o + n_z (σ_z), every tick the depth field is usable, o the
  gauge's offset: a change of z_m in one tick beyond what ż could make (``depth_step_m``) is a
  step of o, carried into ô (``depth_offset_m``) at once — the firmware flies z_m − ô;
* the INS/DVL velocity where the boat has one and it is usable, folded into its vertical share
  c_dvl = v_dvl·cosθ·sinφ + w_dvl·cosθ·cosφ = c + b + n_v (σ_v), b a slowly drifting bias;

with c and b random walks (``heave_accel_mps2``, ``dvl_bias_drift``); a change of c_dvl in one
tick that no force could make (``dvl_step_mps``) is a bias step and goes into b̂ at once; the
INS/DVL sway velocity itself, which the heaviness observer's heeled-turn terms take, has its
steps beyond the same size carried into its own offset (``v_mps`` is the sway less it).
Without the DVL the filter runs on depth alone (b is then unobservable and is left where it
is). Outputs: the depth ẑ, the depth rate ż = −u·sinθ + ĉ — for the loops smoothed once more
by a critically damped second-order filter (``depth_rate_filter_s``), so that the depth
gauge's noise does not reach the planes — and, for the heaviness observer, which needs the
heave velocity without the smoothing's lag, w = the INS/DVL heave velocity itself where it is
usable (its bias makes an offset in the heaviness, not a rate; b̂ would carry a pitch or
depth-gauge fault into it), else ĉ/(cosθ·cosφ).

Pitch for the loops: the INS pitch θ_m and pitch rate q_m are blended by a complementary filter,
θ̂ ← θ̂ + dt·θ̇_m + (dt/τ_θ)(θ_m − θ̂) (``pitch_filter_s`` = τ_θ), θ̇_m = (q − b̄_q)·cosφ − r·sinφ
(the Euler rate: in a heeled turn the yaw rate tilts into pitch; b̄_q the gyro-bias estimate
below, smoothed once more by ``loop_gyro_bias_filter_s`` and less a soft dead band
``loop_gyro_bias_deadband_radps``): the gyros carry the fast motion,
the pitch the slow, so the white noise of neither reaches the planes as chatter. The pitch
rate itself, q − b̄_q, is smoothed by a critically damped second-order filter
(``rate_filter_s``).

The gyro bias, for what rests on q unsmoothed (the heaviness observer's u·q force): a second
complementary filter of the PI form (Mahony et al. 2008) beside the loops' one,

    θ̂_b ← θ̂_b + dt·((q − b̂_q)·cosφ − r·sinφ) + (dt/τ_a)(θ_m − θ̂_b),
    b̂_q ← b̂_q − (dt/τ_b²)(θ_m − θ̂_b)

(``gyro_bias_angle_filter_s`` = τ_a, faster than the loops' τ_θ so that a bias is out before
the flood rule has waited long; ``gyro_bias_filter_s`` = τ_b = 2τ_a, critically damped),

gives ``q_hull_radps`` = q − b̂_q. A change of q in one tick no moment could make
(``gyro_step_radps``) is a gyro step, carried into b̂_q at once (the filter corrects it if it
was noise); a smaller bias setting in shows as a pitch innovation θ_m − θ̂_b growing toward
b·τ_a, and while its smoothed value exceeds ``attitude_innovation_max_rad`` the gyro and the INS
pitch disagree (``pitch_inconsistent``). The
roll gyro gets the same filter on the Euler roll rate φ̇ = p + tanθ·(q·sinφ + r·cosφ)
(``p_hull_radps``, its innovation joining the pitch's in ``attitude_inconsistent``): the heave
model's v·p and p·r terms read a roll-rate bias in a turn as weight. While either gyro and the
INS attitude disagree, and for ``ins_rates_hold_s`` after (the bias estimates' tail),
``q_hull_radps`` and ``p_hull_radps`` are the INS-derived rates below (``hull_rates_from_ins``),
which carry no gyro bias.

Rates from the INS attitude: the Euler rates of the INS pitch, roll and heading, differenced
tick to tick and mapped to the body (p = φ̇ − ψ̇·sinθ, q = θ̇·cosφ + ψ̇·cosθ·sinφ,
r = −θ̇·sinφ + ψ̇·cosθ·cosφ), stand in for a gyro that is out (the rate gyros share one
validity bit): p and r smoothed by the same two stages as the loops' rate, the loops' pitch
rate the same filter on the derived q, and ``q_hull_radps`` the derived q unsmoothed — the
heaviness observer integrates its u·q force, so its sum over ticks is u times the INS pitch's
change and the differenced noise does not add up (smoothed, its 1 s lag read a pull-out as
tonnes). An INS angle changing in one tick by more than ``attitude_step_rad`` (a step, not
motion) holds the derived rates for that tick.

Compiled; a non-finite input skips that update and counts it.
"""

from __future__ import annotations

import math

from subeps.firmware_py.record import F, Record, kernel

PARAMS = Record("nav_params", (
    F("depth_noise_m", "m", "depth gauge noise σ_z", lo=1e-6),
    F("dvl_noise_mps", "m/s", "INS/DVL velocity noise σ_v", lo=1e-6),
    F("heave_accel_mps2", "m/s²", "random walk of c: heave acceleration σ", lo=1e-9),
    F("dvl_bias_drift", "m/s/√s", "random walk of the DVL bias", lo=0.0),
    F("dvl_bias_init_mps", "m/s", "σ of the DVL bias at start", lo=0.0),
    F("dvl_bias_gap_mps", "m/s", "σ of a change of the DVL bias across a gap in the estimate "
      "(a link loss): added to its variance at the restart", lo=0.0),
    F("heave_init_mps", "m/s", "σ of c at start (the heave velocity is not known)", lo=0.0),
    F("rate_filter_s", "s", "time constant of the pitch-rate filter", lo=0.0),
    F("pitch_filter_s", "s", "complementary filter: time constant of the pitch correction",
      lo=1e-3),
    F("depth_rate_filter_s", "s", "smoothing of the loops' depth rate (two first-order stages)",
      lo=0.0),
    F("gyro_bias_angle_filter_s", "s", "gyro-bias filter: time constant of its angle correction "
      "(its own, not the loops' pitch_filter_s)", lo=1e-3),
    F("gyro_bias_filter_s", "s", "complementary filter: time constant of the gyro-bias estimate",
      lo=1e-3),
    F("loop_gyro_bias_filter_s", "s", "smoothing of b̂_q for the loops' pitch and pitch rate",
      lo=0.0),
    F("loop_gyro_bias_deadband_radps", "rad/s", "the loops take the smoothed b̂_q less this "
      "(a soft dead band: a gyro without a bias leaves the loops as they were tuned)", lo=0.0),
    F("gyro_step_radps", "rad/s", "a change of q in one tick beyond this is a gyro step", lo=0.0),
    F("attitude_step_rad", "rad", "the INS pitch or roll changing in one tick by more than this "
      "beyond what the gyro says is a sensor step: carried into that angle's offset for the "
      "gyro-bias filter, not into the gyro's bias", lo=0.0),
    F("attitude_innovation_filter_s", "s", "smoothing of the pitch innovation θ_m − θ̂", lo=0.0),
    F("attitude_innovation_max_rad", "rad", "the smoothed pitch innovation beyond this: the gyro "
      "and the INS pitch disagree", lo=0.0),
    F("dvl_step_mps", "m/s", "the INS/DVL's vertical share changing by more in one tick is a "
      "sensor step: carried into the bias b̂ at once, not into ĉ", lo=0.0),
    F("depth_step_m", "m", "the depth gauge changing in one tick by more than this beyond what "
      "the kinematics say is a gauge step: carried into its offset, not into ẑ", lo=0.0),
    F("depth_step_window_s", "s", "a fresh gauge sample is compared with the last one carried "
      "on the kinematics for up to this long", lo=0.0),
    F("w_from_c_min_cos", "1", "without the DVL, w = ĉ/(cosθ·cosφ) only while cosθ·cosφ exceeds "
      "this (else NaN: near vertical the division magnifies ĉ's error)", lo=0.0),
    F("ins_rates_hold_s", "s", "the heaviness observer keeps the INS-derived p and q this long "
      "after the gyros and the INS attitude agree again (the bias estimates' tail)", lo=0.0),
    F("ins_rate_warm_s", "s", "the rates derived from the INS attitude stand in for the gyros "
      "only once their smoothing has run this long", lo=0.0),
))

STATE = Record("nav_state", (
    F("z_m", "m", "depth estimate ẑ"),
    F("c_mps", "m/s", "vertical share of the sway and heave velocities ĉ"),
    F("bias_mps", "m/s", "INS/DVL vertical velocity bias b̂"),
    F("P", "", "covariance of (z, c, b)", shape=(3, 3)),
    F("depth_rate_mps", "m/s", "depth rate estimate ż"),
    F("depth_rate1_mps", "m/s", "first stage of the loops' depth-rate smoothing"),
    F("depth_rate_smooth_mps", "m/s", "the loops' depth rate"),
    F("w_mps", "m/s", "heave velocity for the heaviness observer (INS/DVL, else ĉ/(cosθcosφ))",
      init=math.nan),
    F("w_from_dvl", "", "w_mps is the INS/DVL's", "?"),
    F("w_switched", "", "w_mps changed its source this tick", "?"),
    F("dvl_lost_s", "s", "time since the last INS/DVL update (inf: none yet)", init=math.inf),
    F("q_radps", "rad/s", "filtered pitch rate"),
    F("q1_radps", "rad/s", "first stage of the pitch-rate filter"),
    F("theta_rad", "rad", "complementary-filter pitch θ̂"),
    F("theta_b_rad", "rad", "pitch of the gyro-bias filter", init=math.nan),
    F("q_bias_radps", "rad/s", "pitch-gyro bias estimate b̂_q"),
    F("q_bias_loop_radps", "rad/s", "the loops' pitch-gyro bias: b̂_q smoothed (its steps at "
      "once)"),
    F("q_last", "rad/s", "the gyro's q of the last tick"),
    F("q_hull_radps", "rad/s", "the gyro's q less its bias estimate (unfiltered); the gyros "
      "out, or hull_rates_from_ins, the INS-derived q"),
    F("ins_rates_left_s", "s", "time left in which q_hull_radps and p_hull_radps stay the "
      "INS-derived rates"),
    F("hull_rates_from_ins", "", "q_hull_radps and p_hull_radps are the INS-derived rates (the "
      "gyros and the INS attitude disagree, or did within ins_rates_hold_s)", "?"),
    F("gyro_steps", "", "gyro steps carried into the bias estimate", "i8"),
    F("attitude_innovation_rad", "rad", "smoothed pitch innovation θ_m − θ̂"),
    F("theta_m_last", "rad", "the INS pitch of the last tick (NaN: none to compare)",
      init=math.nan),
    F("pitch_offset_rad", "rad", "INS pitch steps carried over (the gyro-bias filter's pitch is "
      "the INS pitch less it)"),
    F("phi_m_last", "rad", "the INS roll of the last tick (NaN: none to compare)",
      init=math.nan),
    F("roll_offset_rad", "rad", "INS roll steps carried over"),
    F("attitude_steps", "", "INS attitude steps carried over", "i8"),
    F("phi_b_rad", "rad", "roll of the roll-gyro-bias filter", init=math.nan),
    F("p_bias_radps", "rad/s", "roll-gyro bias estimate b̂_p"),
    F("p_last", "rad/s", "the gyro's p of the last tick", init=math.nan),
    F("p_hull_radps", "rad/s", "the gyro's p less its bias estimate (unfiltered); the gyros "
      "out, the INS-derived p (smoothed)",
      init=math.nan),
    F("roll_innovation_rad", "rad", "smoothed roll innovation φ_m − φ̂_b"),
    F("pitch_inconsistent", "", "the pitch gyro and the INS pitch disagree", "?"),
    F("roll_inconsistent", "", "the roll gyro and the INS roll disagree", "?"),
    F("attitude_inconsistent", "", "the gyros and the INS attitude disagree (a bias not yet "
      "taken out, an attitude step)", "?"),
    F("started", "", "the filter has been initialised", "?"),
    F("dvl_updates", "", "DVL updates taken", "i8"),
    F("c_dvl_last", "m/s", "the INS/DVL's vertical share of the last tick (NaN: none)",
      init=math.nan),
    F("dvl_steps", "", "INS/DVL steps carried into the bias", "i8"),
    F("v_mps", "m/s", "the INS/DVL sway velocity less its steps (NaN: not usable)",
      init=math.nan),
    F("v_last_mps", "m/s", "the INS/DVL sway velocity of the last tick (NaN: none to compare)",
      init=math.nan),
    F("v_offset_mps", "m/s", "INS/DVL sway steps carried over"),
    F("v_steps", "", "INS/DVL sway steps carried into its offset", "i8"),
    F("z_gauge_m", "m", "the last fresh depth-gauge sample carried on the kinematics",
      init=math.nan),
    F("z_gauge_s", "s", "time since that sample (inf: none to compare)", init=math.inf),
    F("depth_offset_m", "m", "depth-gauge steps carried over: ẑ is the gauge less it"),
    F("depth_steps", "", "depth-gauge steps carried into the offset", "i8"),
    F("r_hull_radps", "rad/s", "yaw rate for the heaviness observer: the gyro's, or the "
      "INS-derived one while the gyro is out (NaN: neither)", init=math.nan),
    F("ins_theta_last_rad", "rad", "INS pitch of the last tick, for the derived rates",
      init=math.nan),
    F("ins_phi_last_rad", "rad", "INS roll of the last tick", init=math.nan),
    F("ins_psi_last_rad", "rad", "INS heading of the last tick", init=math.nan),
    F("q_ins_radps", "rad/s", "pitch rate from the INS attitude's change this tick (unsmoothed)",
      init=math.nan),
    F("p_ins1_radps", "rad/s", "first stage of the derived roll rate's smoothing"),
    F("p_ins_radps", "rad/s", "roll rate from the INS attitude, smoothed"),
    F("r_ins1_radps", "rad/s", "first stage of the derived yaw rate's smoothing"),
    F("r_ins_radps", "rad/s", "yaw rate from the INS attitude, smoothed"),
    F("ins_rate_s", "s", "time the derived rates have run without a break"),
    F("ins_span_s", "s", "time since the INS attitude sample the derived rates last took"),
    F("rates_from_ins", "", "this tick's pitch rate is the INS-derived one (the gyros out)",
      "?"),
    F("skipped", "", "updates skipped for a non-finite input", "i8"),
))


@kernel
def reset(s, p, z: float, q: float) -> None:
    """Start at the measured depth, at rest in heave; the DVL bias and the depth gauge's
    offset as far as they are known (a sensor's bias outlasts a link loss, but may have
    changed in it: ``dvl_bias_gap_mps`` joins its variance; at the first start it is
    unknown)."""
    p22 = (s.P[2, 2] + p.dvl_bias_gap_mps ** 2 if s.started and s.P[2, 2] > 0.0
           else p.dvl_bias_init_mps ** 2)
    if not s.started:
        s.bias_mps = 0.0
        s.depth_offset_m = 0.0
        s.v_offset_mps = 0.0
    s.z_m = z - s.depth_offset_m
    s.z_gauge_s = math.inf
    s.c_mps = 0.0
    for i in range(3):
        for j in range(3):
            s.P[i, j] = 0.0
    s.P[0, 0] = p.depth_noise_m ** 2
    s.P[1, 1] = p.heave_init_mps ** 2
    s.P[2, 2] = p22
    s.q_last = q
    s.c_dvl_last = s.v_last_mps = math.nan    # a change across the gap is no step
    s.ins_theta_last_rad = math.nan           # nor a rate
    s.ins_rate_s = 0.0
    s.q_bias_radps = s.q_bias_loop_radps = 0.0
    s.theta_b_rad = math.nan
    s.p_bias_radps = 0.0
    s.p_last = s.phi_b_rad = math.nan
    s.theta_m_last = s.phi_m_last = math.nan
    s.pitch_offset_rad = s.roll_offset_rad = 0.0
    s.depth_rate_mps = s.depth_rate1_mps = s.depth_rate_smooth_mps = 0.0
    s.q_radps = s.q1_radps = q if q == q else 0.0
    s.theta_rad = math.nan
    s.started = True


@kernel
def _update(s, h0: float, h1: float, h2: float, y: float, r: float) -> None:
    """Scalar measurement y = H·x + n (var r), H = (h0, h1, h2)."""
    P = s.P
    ph0 = P[0, 0] * h0 + P[0, 1] * h1 + P[0, 2] * h2
    ph1 = P[1, 0] * h0 + P[1, 1] * h1 + P[1, 2] * h2
    ph2 = P[2, 0] * h0 + P[2, 1] * h1 + P[2, 2] * h2
    sv = h0 * ph0 + h1 * ph1 + h2 * ph2 + r
    if not sv > 0.0:
        return
    k0, k1, k2 = ph0 / sv, ph1 / sv, ph2 / sv
    innov = y - (h0 * s.z_m + h1 * s.c_mps + h2 * s.bias_mps)
    s.z_m += k0 * innov
    s.c_mps += k1 * innov
    s.bias_mps += k2 * innov
    # P ← P − K·(H·P), kept symmetric
    for i in range(3):
        ki = k0 if i == 0 else (k1 if i == 1 else k2)
        for j in range(i, 3):
            phj = ph0 if j == 0 else (ph1 if j == 1 else ph2)
            P[i, j] -= ki * phj
            P[j, i] = P[i, j]


@kernel
def _smooth2(a: float, x_in: float, x1: float, x: float):
    """One tick of the critically damped second-order smoothing the rates and the depth rate
    take: two equal first-order lags, each with gain ``a`` = dt/(τ + dt). Returns (x₁, x)."""
    x1 += a * (x_in - x1)
    return x1, x + a * (x1 - x)


@kernel
def _pi_gyro(p, dt: float, rate: float, gain: float, coupling: float, angle: float, est: float,
             bias: float, last: float, innov: float, angle_last: float, offset: float):
    """One tick of a gyro-bias filter (a complementary filter of the PI form, Mahony et al.
    2008) on one axis: the gyro ``rate`` (times ``gain``, plus ``coupling``: the axis's Euler
    rate) against the INS ``angle``. A change of the rate in one tick no moment could make is a
    gyro step, carried into the bias at once; a change of the angle in one tick beyond what the
    gyro says (``attitude_step_rad``) an INS step, carried into the angle's ``offset`` (taken
    for gyro bias, a 2.5° pitch bias held the flood rule for 20 s and read as weight: seed 24
    run 5175). Returns (est, bias, innovation, hull rate, gyro step, offset, angle step)."""
    step = last == last and abs(rate - last) > p.gyro_step_radps
    if step:
        bias += rate - last
    hull = rate - bias
    jump = angle - angle_last - dt * (rate * gain + coupling)
    angle_step = angle_last == angle_last and abs(jump) > p.attitude_step_rad
    if angle_step:
        offset += jump
    angle -= offset
    if not est == est:
        return angle, bias, innov, hull, step, offset, angle_step
    err = angle - est
    innov += dt / (p.attitude_innovation_filter_s + dt) * (err - innov)
    est += dt * (hull * gain + coupling) + dt / p.gyro_bias_angle_filter_s * err
    bias -= dt / (p.gyro_bias_filter_s * p.gyro_bias_filter_s) * err
    return est, bias, innov, hull, step, offset, angle_step


@kernel
def _gyro_bias(s, p, dt: float, q_meas: float, th: float, cphi: float, yaw_tilt: float) -> None:
    """The pitch gyro's bias b̂_q and the gyro/INS-pitch consistency (a second complementary
    filter beside the loops' one: the loops keep their tuned filter), on θ̇ = q·cosφ − r·sinφ."""
    est, bias, innov, hull, step, offset, jump = _pi_gyro(
        p, dt, q_meas, cphi, -yaw_tilt, th, s.theta_b_rad, s.q_bias_radps, s.q_last,
        s.attitude_innovation_rad, s.theta_m_last, s.pitch_offset_rad)
    s.gyro_steps += step
    s.attitude_steps += jump
    s.q_last, s.theta_m_last, s.pitch_offset_rad = q_meas, th, offset
    s.q_bias_radps, s.q_hull_radps, s.theta_b_rad, s.attitude_innovation_rad = (bias, hull, est,
                                                                                innov)
    s.pitch_inconsistent = abs(innov) > p.attitude_innovation_max_rad


@kernel
def _roll_gyro_bias(s, p, dt: float, p_meas: float, phi: float, th: float, q: float,
                    r: float) -> None:
    """The roll gyro's bias b̂_p, as the pitch gyro's, on the Euler roll rate
    φ̇ = p + tanθ·(q·sinφ + r·cosφ): the heave model's v·p and p·r terms read a roll-rate bias
    in a turn as weight (−0.008 rad/s at 12.7 kn in a turn read as 9 t: seed 24 run 5411)."""
    if not abs(p_meas + phi + th) < math.inf:
        s.p_hull_radps = s.p_last = s.phi_b_rad = s.phi_m_last = math.nan
        s.roll_innovation_rad = 0.0
        s.roll_inconsistent = False
        return
    coupling = math.tan(th) * (q * math.sin(phi) + r * math.cos(phi))
    est, bias, innov, hull, step, offset, jump = _pi_gyro(
        p, dt, p_meas, 1.0, coupling if abs(coupling) < math.inf else 0.0, phi, s.phi_b_rad,
        s.p_bias_radps, s.p_last, s.roll_innovation_rad, s.phi_m_last, s.roll_offset_rad)
    s.gyro_steps += step
    s.attitude_steps += jump
    s.p_last, s.phi_m_last, s.roll_offset_rad = p_meas, phi, offset
    s.p_bias_radps, s.p_hull_radps, s.phi_b_rad, s.roll_innovation_rad = bias, hull, est, innov
    s.roll_inconsistent = abs(innov) > p.attitude_innovation_max_rad


@kernel
def _ins_rates(s, p, dt: float, th: float, phi: float, psi: float, attitude_ok: bool) -> None:
    """The body rates from the INS attitude's change since its last sample (see the module
    docstring); held through a sample the validator held back, restarted after a longer gap
    (``rate_filter_s``)."""
    s.ins_span_s += dt
    if not (attitude_ok and abs(th + phi + psi) < math.inf):
        if s.ins_span_s > p.rate_filter_s:
            s.ins_theta_last_rad = math.nan
            s.ins_rate_s = 0.0
            s.q_ins_radps = math.nan
        return
    dth, dphi = th - s.ins_theta_last_rad, phi - s.ins_phi_last_rad
    dpsi = psi - s.ins_psi_last_rad
    dpsi -= 2.0 * math.pi * math.floor((dpsi + math.pi) / (2.0 * math.pi))
    span = s.ins_span_s
    if not abs(dth + dphi + dpsi) < math.inf:
        s.ins_rate_s = 0.0
        s.q_ins_radps = math.nan
    # an angle changing by more than attitude_step_rad a tick is a step, not motion: held
    elif max(abs(dth), abs(dphi), abs(dpsi)) <= p.attitude_step_rad * span / dt:
        st, ct = math.sin(th), math.cos(th)
        sp, cp = math.sin(phi), math.cos(phi)
        pr = (dphi - dpsi * st) / span
        s.q_ins_radps = (dth * cp + dpsi * ct * sp) / span
        rr = (-dth * sp + dpsi * ct * cp) / span
        if s.ins_rate_s == 0.0:
            s.p_ins1_radps = s.p_ins_radps = s.r_ins1_radps = s.r_ins_radps = 0.0
        a = span / (p.rate_filter_s + span)
        s.p_ins1_radps, s.p_ins_radps = _smooth2(a, pr, s.p_ins1_radps, s.p_ins_radps)
        s.r_ins1_radps, s.r_ins_radps = _smooth2(a, rr, s.r_ins1_radps, s.r_ins_radps)
        s.ins_rate_s += span
    s.ins_theta_last_rad, s.ins_phi_last_rad, s.ins_psi_last_rad = th, phi, psi
    s.ins_span_s = 0.0


@kernel
def _dead_reckon(s, dt: float, q: float, p_meas: float, r: float) -> bool:
    """The INS attitude out: θ̂ and φ̂ carried on the Euler rates of the gyros less their bias
    estimates (held: no angle to correct them on). False (nothing carried) without them."""
    if not (abs(q + p_meas + r + s.theta_rad + s.phi_b_rad) < math.inf):
        return False
    th, phi = s.theta_rad, s.phi_b_rad
    cphi, sphi = math.cos(phi), math.sin(phi)
    qh, ph = q - s.q_bias_radps, p_meas - s.p_bias_radps
    pitch_rate = qh * cphi - r * sphi
    s.theta_rad = th + dt * pitch_rate
    s.theta_b_rad = (s.theta_b_rad if s.theta_b_rad == s.theta_b_rad else th) + dt * pitch_rate
    s.phi_b_rad = phi + dt * (ph + math.tan(th) * (q * sphi + r * cphi))
    s.q_hull_radps, s.p_hull_radps = qh, ph
    s.hull_rates_from_ins = False
    s.q_last, s.p_last = q, p_meas
    s.theta_m_last = s.phi_m_last = math.nan     # the INS angles after the gap: no step
    return True


@kernel
def _loop_gyro_bias(s, p) -> float:
    """The pitch-gyro bias the loops take out: the smoothed b̂_q less a soft dead band."""
    b, db = s.q_bias_loop_radps, p.loop_gyro_bias_deadband_radps
    return b - db if b > db else (b + db if b < -db else 0.0)


@kernel
def update(s, p, dt: float, z_meas: float, depth_ok: bool, th: float, phi: float, u: float,
           q_meas: float, r_meas: float, v_dvl: float, w_dvl: float, dvl_ok: bool,
           p_meas: float = math.nan, attitude_ok: bool = True, depth_new: bool = True,
           psi: float = math.nan) -> None:
    """One tick: predict with the log speed and attitude, then take the depth gauge (its fresh
    samples, ``depth_new``, checked for steps) and (if usable) the INS/DVL velocity. Without a
    current INS attitude (``attitude_ok`` False) pitch and roll are carried on the gyros, less
    their bias estimates, which are held; without the gyros (``q_meas``, ``r_meas`` or
    ``p_meas`` NaN) their rates are taken from the INS attitude and heading ``psi`` (once the
    derived rates have run ``ins_rate_warm_s``), the bias estimates held and the gyro/INS
    consistency flags clear (there is no gyro to disagree)."""
    if not attitude_ok and s.started:
        dr = _dead_reckon(s, dt, q_meas, p_meas, r_meas)
        if dr:
            th, phi = s.theta_rad, s.phi_b_rad
    else:
        dr = False
    _ins_rates(s, p, dt, th, phi, psi, attitude_ok)
    if not (abs(th + phi + u + dt) < math.inf and dt > 0.0):
        s.skipped += 1
        return
    if not s.started:
        reset(s, p, z_meas, q_meas)
    warm = s.ins_rate_s >= p.ins_rate_warm_s
    s.rates_from_ins = not abs(q_meas) < math.inf and warm
    s.r_hull_radps = (r_meas if abs(r_meas) < math.inf
                      else (s.r_ins_radps if warm else math.nan))
    # the loops fly the gyro less a smoothed bias estimate: a raw 0.009 rad/s bias put 2.5°
    # into their pitch and 5° of plane through the rate term, and the boat 0.7 m past the
    # SOE's deep boundary at 17 kn (seed 27 run 1913); the filter's own estimate, unsmoothed,
    # made the pitch ring in depth changes
    a = dt / (p.rate_filter_s + dt)
    if dr:
        qh = q_meas - _loop_gyro_bias(s, p)
        s.q1_radps, s.q_radps = _smooth2(a, qh, s.q1_radps, s.q_radps)
    elif abs(q_meas) < math.inf:
        cphi, sphi = math.cos(phi), math.sin(phi)
        yaw_tilt = r_meas * sphi if r_meas == r_meas else 0.0
        b0, steps0 = s.q_bias_radps, s.gyro_steps
        _gyro_bias(s, p, dt, q_meas, th, cphi, yaw_tilt)
        if s.gyro_steps != steps0:            # a gyro step: at once, as in b̂_q
            s.q_bias_loop_radps += s.q_bias_radps - b0
        else:
            s.q_bias_loop_radps += dt / (p.loop_gyro_bias_filter_s + dt) * (
                s.q_bias_radps - s.q_bias_loop_radps)
        qh = q_meas - _loop_gyro_bias(s, p)
        s.q1_radps, s.q_radps = _smooth2(a, qh, s.q1_radps, s.q_radps)
        if s.theta_rad == s.theta_rad:
            # while the gyro and the INS pitch disagree (a bias not yet out) the INS pitch
            # corrects faster, so the bias's lag does not reach the planes as pitch
            tau = p.gyro_bias_angle_filter_s if s.pitch_inconsistent else p.pitch_filter_s
            s.theta_rad += dt * (qh * cphi - yaw_tilt) + dt / tau * (th - s.theta_rad)
        else:
            s.theta_rad = th
    else:
        # the gyro out: the loops' rate filter runs on the INS-derived q; the gyro-bias filter
        # restarts from the INS pitch once the gyro is back (its bias estimate kept), a change
        # across the gap being no step
        s.theta_rad = th
        s.q_hull_radps = s.q_ins_radps if s.rates_from_ins else math.nan
        if s.rates_from_ins:
            s.q1_radps, s.q_radps = _smooth2(a, s.q_ins_radps, s.q1_radps, s.q_radps)
        s.q_last = s.theta_b_rad = s.theta_m_last = math.nan
        s.attitude_innovation_rad = 0.0
        s.pitch_inconsistent = False
    if not dr:
        _roll_gyro_bias(s, p, dt, p_meas, phi, th, q_meas, s.r_hull_radps)
        if not abs(p_meas) < math.inf and warm:
            s.p_hull_radps = s.p_ins_radps
    s.attitude_inconsistent = s.pitch_inconsistent or s.roll_inconsistent
    # a bias the gyro-bias filters have not yet taken out is in q − b̂_q (through u·q) and in
    # p − b̂_p (v·p, p·r) and reads as tonnes; the INS-derived rates have none (a 0.006 rad/s
    # pitch-gyro bias ending 4.5 s after an aft hole opened held the flood rule for 12 s: found
    # 2.1 s late, seed 42 run 5868; a -0.006 rad/s roll-gyro bias, seed 44 run 5852)
    s.ins_rates_left_s = (p.ins_rates_hold_s if s.attitude_inconsistent
                          else max(s.ins_rates_left_s - dt, 0.0))
    s.hull_rates_from_ins = (s.ins_rates_left_s > 0.0 and attitude_ok and warm and not dr
                             and s.ins_span_s == 0.0      # a fresh sample this tick
                             and abs(s.q_ins_radps + s.p_ins_radps) < math.inf)
    if s.hull_rates_from_ins:
        s.q_hull_radps, s.p_hull_radps = s.q_ins_radps, s.p_ins_radps
    th = s.theta_rad                          # the kinematics use the filtered pitch too
    st, ct = math.sin(th), math.cos(th)
    sp, cp = math.sin(phi), math.cos(phi)
    # predict: z += dt·(−u sinθ + c); c, b random walks
    zdot = -u * st + s.c_mps
    s.z_m += dt * zdot
    if s.z_gauge_s <= p.depth_step_window_s:
        s.z_gauge_m += dt * zdot
        s.z_gauge_s += dt
    P = s.P
    p00 = P[0, 0] + dt * (P[1, 0] + P[0, 1]) + dt * dt * P[1, 1]
    p01 = P[0, 1] + dt * P[1, 1]
    p02 = P[0, 2] + dt * P[1, 2]
    P[0, 0] = p00
    P[0, 1] = P[1, 0] = p01
    P[0, 2] = P[2, 0] = p02
    P[1, 1] += p.heave_accel_mps2 ** 2 * dt
    P[2, 2] += p.dvl_bias_drift ** 2 * dt
    if depth_ok and abs(z_meas) < math.inf:
        # a gauge step no motion could make (a bias setting in or ending: −4.9 m at 17 kn let
        # the EPS take the boat 0.8 m past the SOE's deep boundary, seed 27 run 8524); the
        # validator holds a big step back for a few ticks, so the comparison is with the last
        # fresh sample carried on the kinematics
        if depth_new:
            jump = z_meas - s.z_gauge_m
            if s.z_gauge_s <= p.depth_step_window_s and abs(jump) > p.depth_step_m:
                s.depth_offset_m += jump
                s.depth_steps += 1
            s.z_gauge_m = z_meas
            s.z_gauge_s = 0.0
        _update(s, 1.0, 0.0, 0.0, z_meas - s.depth_offset_m, p.depth_noise_m ** 2)
    elif depth_ok:
        s.skipped += 1
    cc = ct * cp
    # the sway velocity for the heave model's v², v·r and v·p terms, less its steps: a 0.27 m/s
    # bias setting in read as 3.5 t lighter and a flood was found 2.7 s late (seed 29 run 1827)
    if abs(v_dvl) < math.inf:
        if abs(v_dvl - s.v_last_mps) > p.dvl_step_mps:
            s.v_offset_mps += v_dvl - s.v_last_mps
            s.v_steps += 1
        s.v_last_mps = v_dvl
        s.v_mps = v_dvl - s.v_offset_mps
    else:
        s.v_last_mps = s.v_mps = math.nan
    v_c = s.v_mps if abs(v_dvl) < math.inf else 0.0   # w without v: the roll term is small
    from_dvl = dvl_ok and abs(w_dvl) < math.inf
    if from_dvl:
        c_dvl = v_c * ct * sp + w_dvl * ct * cp
        step = c_dvl - s.c_dvl_last
        if abs(step) > p.dvl_step_mps:          # no force moves the hull that fast: a bias
            s.bias_mps += step                  # step, not heave (in ĉ it was 0.3 m/s of
            P[2, 2] += 2.0 * p.dvl_noise_mps ** 2   # depth rate for seconds: seed 22 run 286)
            s.dvl_steps += 1
        s.c_dvl_last = c_dvl
        _update(s, 0.0, 1.0, 1.0, c_dvl, p.dvl_noise_mps ** 2)
        s.dvl_updates += 1
        s.w_mps = w_dvl
    else:
        s.c_dvl_last = math.nan
        s.w_mps = s.c_mps / cc if cc > p.w_from_c_min_cos else math.nan
    s.w_switched = from_dvl != s.w_from_dvl
    s.w_from_dvl = from_dvl
    s.dvl_lost_s = 0.0 if from_dvl else s.dvl_lost_s + dt
    s.depth_rate_mps = -u * st + s.c_mps
    a = dt / (p.depth_rate_filter_s + dt)
    s.depth_rate1_mps, s.depth_rate_smooth_mps = _smooth2(a, s.depth_rate_mps, s.depth_rate1_mps,
                                                          s.depth_rate_smooth_mps)
