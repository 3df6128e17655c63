"""Autopilot: depth → pitch → planes, heading → rudder, speed → rpm. Gains are data
(``autopilot_<vehicle>.toml``); every loop's sign lives in its gains.

The depth loop is split in two stages so that the EPS can act between them, as the paper's
command-limiting architecture does: :func:`depth_stage` turns the (limited) depth order into a
pitch command through a prefilter and a PID; the EPS clips that pitch command (and
:func:`pitch_command_used` tells the depth PID what was flown, so its integrator does not wind
up against the EPS); :func:`attitude_stage` flies it with the planes. The speed order goes
through a reference that never asks more acceleration than the shaft can give
(``speed_accel_mps2``), so the speed loop tracks it without the overshoot a wound-up integrator
gives. A surface left out after a casualty (``stern_ok``/``sail_ok``/``rudder_ok`` false) is not
commanded; the remaining plane flies the pitch.

Signs: depth z positive down; pitch θ positive bow up; plane angles positive = dive (both
planes); rudder positive turns the boat to port (negative yaw rate).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from subeps.firmware_py import pid, prefilter
from subeps.firmware_py.arith import clip, lerp_table, wrap_pi
from subeps.firmware_py.record import F, ParameterError, Record, fill, kernel
from subeps.firmware_py.signals import KNOT_MPS

DATA_DIR = Path(__file__).with_name("data")
MAX_BREAKPOINTS = 12

PARAMS = Record("autopilot_params", (
    F("dt_s", "s", "tick period", lo=1e-4),
    F("depth_ki", "rad/(m·s)", "depth loop integral gain (negative: deeper → bow up)"),
    F("pitch_cmd_max_rad", "rad", "pitch-command limit of the depth loop", lo=0.0),
    F("pitch_kp", "rad/rad", "stern plane per rad of pitch error (negative)"),
    F("pitch_ki", "rad/(rad·s)", "stern plane integral gain (negative)"),
    F("pitch_kq", "rad/(rad/s)", "stern plane per rad/s of pitch rate (positive: up → dive)"),
    F("pitch_ref_rate_radps", "rad/s", "the pitch reference follows the command at most this fast",
      lo=1e-6),
    F("pitch_integrator_band_rad", "rad", "the pitch integrator only shrinks while the pitch is "
      "more than this off the reference (while the depth loop flies)", lo=0.0),
    F("sail_kzdot", "rad/(m/s)", "sail plane per m/s of depth-rate error"),
    F("sail_pitch_share", "1", "sail planes' share of a pitch command when the stern "
      "planes are out", lo=0.0),
    F("plane_filter_s", "s", "first-order smoothing of the plane commands", lo=0.0),
    F("stern_max_rad", "rad", "stern-plane command limit", lo=0.0),
    F("sail_max_rad", "rad", "sail-plane command limit", lo=0.0),
    F("heading_kp", "rad/rad", "rudder per rad of heading error (negative)"),
    F("heading_kr", "rad/(rad/s)", "rudder per rad/s of yaw rate"),
    F("rudder_max_rad", "rad", "rudder command limit", lo=0.0),
    F("speed_kp", "rpm/(m/s)", "speed loop proportional gain"),
    F("speed_ki", "rpm/m", "speed loop integral gain"),
    F("speed_accel_mps2", "m/s²", "acceleration of the speed reference", lo=1e-4),
    F("speed_turn_gain", "1", "feed-forward rpm raised by this fraction in a full-rudder turn "
      "(× (r'/r'_full)², r' = r·L/U): a turn's drag", lo=0.0),
    F("turn_rate_full_nd", "1", "r' = r·L/U of a steady full-rudder turn", lo=1e-3),
    F("hull_length_m", "m", "L of r'", lo=1e-3),
    F("speed_integrator_band_mps", "m/s", "the speed integrator only shrinks while the speed "
      "is further than this from its reference; a boat further than this short of a moving "
      "reference brings the reference to its speed", lo=0.0),
    F("rpm_max", "rpm", "shaft order limit", lo=0.0),
    F("plane_ref_speed_mps", "m/s", "speed at which the plane gains are nominal", lo=0.1),
    F("plane_gain_max", "1", "largest low-speed plane-gain factor (U_ref/U)²", lo=1.0),
    F("depth_rate_limit_mps", "m/s", "depth reference rate limit", lo=0.0),
    F("depth_rate_per_speed2", "1/(m/s)", "reference rate per (m/s)² of speed", lo=0.0),
    F("depth_rate_min_mps", "m/s", "smallest reference rate limit", lo=0.0),
    F("depth_ref_moving_mps", "m/s", "the depth integrator only shrinks while the reference "
      "moves faster than this", lo=0.0),
    F("depth_filter", dtype=prefilter.PARAMS),
    F("depth_pid", dtype=pid.PARAMS),
    F("pitch_pid", dtype=pid.PARAMS),
    F("speed_pid", dtype=pid.PARAMS),
    F("n_rpm_ff", "", "rpm feed-forward breakpoints", "i8"),
    F("rpm_ff_speed_mps", "m/s", "", shape=(MAX_BREAKPOINTS,)),
    F("rpm_ff_rpm", "rpm", "", shape=(MAX_BREAKPOINTS,)),
    F("n_depth_gains", "", "depth gain breakpoints", "i8"),
    F("depth_gain_speed_mps", "m/s", "", shape=(MAX_BREAKPOINTS,)),
    F("depth_kp", "rad/m", "depth loop proportional gain (negative)", shape=(MAX_BREAKPOINTS,)),
    F("depth_kd", "rad/(m/s)", "depth-rate gain (negative)", shape=(MAX_BREAKPOINTS,)),
))

STATE = Record("autopilot_state", (
    F("depth_filter", dtype=prefilter.STATE),
    F("depth_pid", dtype=pid.STATE),
    F("pitch_pid", dtype=pid.STATE),
    F("speed_pid", dtype=pid.STATE),
    F("depth_ref_m", "m", "prefiltered depth reference"),
    F("speed_ref_mps", "m/s", "acceleration-limited speed reference"),
    F("pitch_cmd_rad", "rad", "the depth stage's pitch command"),
    F("pitch_flown_rad", "rad", "the pitch command flown (after a pitch order and the EPS)"),
    F("pitch_ref_rad", "rad", "the rate-limited pitch reference of the pitch loop",
      init=math.nan),
    F("pitch_gain", "1", "the plane gain (plane_gain) the pitch integrator was last scaled to"),
    F("stern_cmd_rad", "rad", "stern-plane command"),
    F("sail_cmd_rad", "rad", "sail-plane command"),
    F("rudder_cmd_rad", "rad", "rudder command"),
    F("rpm_cmd", "rpm", "shaft order"),
))

_SCALARS = ("depth_ki", "pitch_cmd_max_rad", "pitch_kp", "pitch_ki", "pitch_kq",
            "pitch_ref_rate_radps", "pitch_integrator_band_rad", "sail_kzdot",
            "sail_pitch_share", "plane_filter_s", "stern_max_rad", "sail_max_rad", "heading_kp",
            "heading_kr",
            "rudder_max_rad", "speed_kp", "speed_ki", "speed_accel_mps2", "speed_turn_gain",
            "turn_rate_full_nd", "hull_length_m",
            "speed_integrator_band_mps", "rpm_max",
            "plane_ref_speed_mps", "plane_gain_max", "depth_rate_limit_mps",
            "depth_rate_per_speed2", "depth_rate_min_mps", "depth_ref_moving_mps")


def load_params(p, vehicle: str = "suboff70", dt: float = 0.05,
                path: str | Path | None = None) -> None:
    """Fill the autopilot's parameter record view ``p`` from its data file."""
    f = Path(path) if path else DATA_DIR / f"autopilot_{vehicle}.toml"
    raw = tomllib.loads(f.read_text())
    raw.pop("source", None)
    tables = {k: raw.pop(k, None) for k in ("rpm_feedforward", "depth_schedule",
                                             "depth_prefilter")}
    for k, t in tables.items():
        if not isinstance(t, dict):
            raise ParameterError(f"{f}: missing table [{k}]")
    scal = {k: v for k, v in raw.items()}
    fill(Record("autopilot_scalars", tuple(PARAMS.field(n) for n in _SCALARS)), p, scal,
         str(f))
    p["dt_s"] = dt
    pf = dict(tables["depth_prefilter"])
    pf.pop("source", None)
    fill(prefilter.PARAMS, p["depth_filter"], pf, str(f), "depth_prefilter.")
    for name, lo, hi, track in (("depth_pid", -p["pitch_cmd_max_rad"], p["pitch_cmd_max_rad"], 0.0),
                                ("pitch_pid", -p["stern_max_rad"], p["stern_max_rad"], 0.0),
                                ("speed_pid", -p["rpm_max"], p["rpm_max"], 0.0)):
        q = p[name]
        q["out_min"], q["out_max"], q["tf_s"], q["tracking_s"] = lo, hi, 0.0, track
    _table(f, "rpm_feedforward", tables["rpm_feedforward"], ("speed_kn", "rpm"), p,
           "n_rpm_ff", ("rpm_ff_speed_mps", "rpm_ff_rpm"))
    _table(f, "depth_schedule", tables["depth_schedule"], ("speed_kn", "kp", "kd"), p,
           "n_depth_gains", ("depth_gain_speed_mps", "depth_kp", "depth_kd"))


def _table(f: Path, name: str, t: dict, keys: tuple[str, ...], p, count: str,
           cols: tuple[str, ...]) -> None:
    t = {k: v for k, v in t.items() if k != "source"}
    if set(t) != set(keys):
        raise ParameterError(f"{f}: [{name}] needs keys {list(keys)}, got {sorted(t)}")
    n = len(t[keys[0]])
    if not 1 <= n <= MAX_BREAKPOINTS or any(len(t[k]) != n for k in keys):
        raise ParameterError(f"{f}: [{name}]: 1..{MAX_BREAKPOINTS} breakpoints, equal lengths")
    xs = [float(v) * KNOT_MPS for v in t[keys[0]]]
    if any(b <= a for a, b in zip(xs, xs[1:], strict=False)):
        raise ParameterError(f"{f}: [{name}].{keys[0]} must increase strictly")
    p[count] = n
    p[cols[0]][:n] = xs
    for k, c in zip(keys[1:], cols[1:], strict=True):
        p[c][:n] = [float(v) for v in t[k]]


@kernel
def reset(s, p, depth_m: float, speed_mps: float) -> None:
    """Bumpless start from the measured state."""
    prefilter.reset(s.depth_filter, depth_m, 0.0)
    pid.set_gains(s.depth_pid, p.depth_pid, lerp_table(p.depth_gain_speed_mps, p.depth_kp,
                                                       p.n_depth_gains, speed_mps),
                  p.depth_ki, 0.0)
    pid.reset(s.depth_pid, p.depth_pid, 0.0)
    pid.set_gains(s.pitch_pid, p.pitch_pid, p.pitch_kp, p.pitch_ki, 0.0)
    pid.reset(s.pitch_pid, p.pitch_pid, 0.0)
    pid.set_gains(s.speed_pid, p.speed_pid, p.speed_kp, p.speed_ki, 0.0)
    pid.reset(s.speed_pid, p.speed_pid, 0.0)
    s.depth_ref_m = depth_m
    s.speed_ref_mps = speed_mps if speed_mps == speed_mps else 0.0
    s.pitch_ref_rad = math.nan              # taken from the measured pitch on the first tick
    s.pitch_gain = 0.0


@kernel
def plane_gain(p, speed_mps: float) -> float:
    """(U_ref/U)² between 1 and ``plane_gain_max``: plane lift falls with U², so below the
    reference speed the plane gains grow; above it they are held (the hull is unstable there
    and needs the full gain)."""
    k = (p.plane_ref_speed_mps / max(abs(speed_mps), 1.0)) ** 2
    return clip(k, 1.0, p.plane_gain_max)


@kernel
def depth_stage(s, p, depth_order_m: float, depth_m: float, depth_rate_mps: float,
                speed_mps: float) -> float:
    """Prefilter the depth order and return the pitch command (rad) that flies it.

    The reference's rate limit grows with U² (plane authority does), so the reference does not
    run away from a slow boat and wind up the integrator; kp and kd are scheduled on speed.
    """
    dt = p.dt_s
    if abs(speed_mps) < 1e300:
        s.depth_filter.rate_limit = clip(p.depth_rate_per_speed2 * speed_mps * speed_mps,
                                         p.depth_rate_min_mps, p.depth_rate_limit_mps)
        kp = lerp_table(p.depth_gain_speed_mps, p.depth_kp, p.n_depth_gains, speed_mps)
        pid.set_gains(s.depth_pid, p.depth_pid, kp, p.depth_ki, 0.0)
    ref = prefilter.update(s.depth_filter, p.depth_filter, depth_order_m, dt)
    s.depth_ref_m = ref
    kd = lerp_table(p.depth_gain_speed_mps, p.depth_kd, p.n_depth_gains, speed_mps)
    # while the reference moves, the integrator may only shrink: the boat lags a moving
    # reference, and integrating that lag is what overshoots the order
    moving = abs(s.depth_filter.rate) > p.depth_ref_moving_mps
    s.pitch_cmd_rad = pid.update(s.depth_pid, p.depth_pid, ref, depth_m, dt,
                                 kd * (s.depth_filter.rate - depth_rate_mps), moving)
    return s.pitch_cmd_rad


@kernel
def bound_reference(s, lo_m: float, hi_m: float) -> None:
    """Keep the depth reference inside the depth limits in force ``[lo_m, hi_m]``.

    A depth limit that moves (the SOE boundary falls as the boat slows in a turn) reaches the
    loop through the prefilter, which takes minutes for a depth change: the reference then lags
    the limit and flies the boat past it. On the limit, the reference's rate toward it is
    dropped, so the loop pulls the boat back at once; a limit moving away is followed through
    the prefilter as any order."""
    f = s.depth_filter
    if f.position > hi_m:
        f.position = hi_m
        if f.rate > 0.0:
            f.rate = 0.0
    elif f.position < lo_m:
        f.position = lo_m
        if f.rate < 0.0:
            f.rate = 0.0


@kernel
def follow(s, depth_m: float, depth_rate_mps: float) -> None:
    """While something else flies the pitch (a pitch order), the depth reference stays on the
    boat's depth and rate: the depth loop then takes over without a step."""
    prefilter.reset(s.depth_filter, depth_m, depth_rate_mps)
    s.depth_ref_m = depth_m


@kernel
def pitch_command_used(s, p, used_rad: float, depth_loop_flies: bool) -> None:
    """The pitch command actually flown (after the EPS or a pitch order). While the depth loop
    flies, its PID's integrator is tracked to it, as to its own saturation (back-calculation).
    Under a pitch order it is not: the integrator is the trim that holds depth (heaviness),
    and tracked to a held −11° order it came back as −11° of trim that took minutes to bleed
    off, diving the boat into the deep limit (campaign seed 6 run 3348)."""
    s.pitch_flown_rad = used_rad
    d = s.depth_pid
    if depth_loop_flies and used_rad == used_rad and used_rad != s.pitch_cmd_rad:
        g = d.aw_rate * p.dt_s
        d.integral += (g if g < 1.0 else 1.0) * (used_rad - s.pitch_cmd_rad)


@kernel
def attitude_stage(s, p, pitch_cmd_rad: float, pitch_rad: float, q_radps: float,
                   depth_rate_mps: float, speed_mps: float, stern_ok: bool,
                   sail_ok: bool, depth_loop_flies: bool = True) -> None:
    """The stern planes fly the pitch command, the sail planes damp the depth-rate error;
    with the stern planes out, the sail planes fly the pitch. The pitch loop's reference follows
    the command at no more than ``pitch_ref_rate_radps`` and its integrator may only shrink
    while the reference moves (a 20° step of a pitch order flown at once overshot by 5°) and
    while the pitch is more than ``pitch_integrator_band_rad`` off it (a dive pitched 6° past
    its command wound 7° of rise plane into it, and the pitch order after it overshot by 6°:
    campaign seed 28 run 4354) — while the depth loop flies (``depth_loop_flies``): a boat
    short of a pitch order needs the trim it builds on the way (with the band there too,
    twice as many pitch orders went unreached, seed 27, and a 6° band did not help). The
    integrator's plane is scaled with the plane gain, so that it stands for the same moment as
    the speed changes: held as an angle, the rise plane built at 6.5 kn pitched a boat
    speeding up to 10 kn 5.6° over its command (campaign seed 15 run 1045)."""
    k = plane_gain(p, speed_mps)
    pid.set_gains(s.pitch_pid, p.pitch_pid, k * p.pitch_kp, k * p.pitch_ki, 0.0)
    if s.pitch_gain > 0.0:
        s.pitch_pid.integral *= k / s.pitch_gain
    s.pitch_gain = k
    if not s.pitch_ref_rad == s.pitch_ref_rad:
        s.pitch_ref_rad = pitch_rad if pitch_rad == pitch_rad else 0.0
    moving = False
    if pitch_cmd_rad == pitch_cmd_rad:
        step = p.pitch_ref_rate_radps * p.dt_s
        d = pitch_cmd_rad - s.pitch_ref_rad
        moving = abs(d) > step
        s.pitch_ref_rad += clip(d, -step, step)
    held = moving or (depth_loop_flies
                      and not abs(s.pitch_ref_rad - pitch_rad) <= p.pitch_integrator_band_rad)
    pitch = pid.update(s.pitch_pid, p.pitch_pid, s.pitch_ref_rad, pitch_rad, p.dt_s,
                       k * p.pitch_kq * q_radps, held)
    sail = p.sail_kzdot * k * (s.depth_filter.rate - depth_rate_mps)
    if not stern_ok:
        sail = p.sail_pitch_share * pitch
        pitch = 0.0
    sail = clip(sail, -p.sail_max_rad, p.sail_max_rad) if sail_ok else 0.0
    a = p.dt_s / (p.plane_filter_s + p.dt_s)        # the planes' wear: no sample noise
    s.stern_cmd_rad += a * (pitch - s.stern_cmd_rad) if stern_ok else -s.stern_cmd_rad
    s.sail_cmd_rad += a * (sail - s.sail_cmd_rad) if sail_ok else -s.sail_cmd_rad


@kernel
def heading_stage(s, p, heading_order_rad: float, heading_rad: float, r_radps: float,
                  speed_mps: float, rudder_ok: bool) -> float:
    k = plane_gain(p, speed_mps)
    cmd = k * (p.heading_kp * wrap_pi(heading_order_rad - heading_rad) + p.heading_kr * r_radps)
    s.rudder_cmd_rad = clip(cmd, -p.rudder_max_rad, p.rudder_max_rad) if rudder_ok else 0.0
    return s.rudder_cmd_rad


@kernel
def speed_stage(s, p, speed_order_mps: float, speed_mps: float, r_radps: float = 0.0) -> float:
    """rpm = feed-forward(reference) + PI(reference − speed), the feed-forward raised in a turn
    (``speed_turn_gain`` on the squared non-dimensional yaw rate: the drag builds with it); the
    reference moves toward the
    order at no more than ``speed_accel_mps2``. While it moves, or while the speed is more than
    ``speed_integrator_band_mps`` off it (a hard turn's drag slows the boat), the integrator may
    only shrink: the boat lags a moving reference or recovers from a disturbance by its own time
    constant, and integrating that lag is what overshoots the order afterwards. A reference
    moving toward the order with the boat more than that band short of it on the order's side
    is first brought to the boat's speed (not past the order): a turn slowed a boat to
    13.4 kn under a 16.5 kn reference, the EPS then cut its speed order to 13.5 kn at the speed
    cliff, and the reference, ramping down from 16.5 kn at ``speed_accel_mps2``, kept the
    shaft at 175 rpm while the boat gained 1.6 kn past the cliff (campaign seed 46 run 7575).
    Within the band the speed log's noise does not move the reference."""
    step = p.speed_accel_mps2 * p.dt_s
    band = p.speed_integrator_band_mps
    moving = False
    if speed_order_mps == speed_order_mps:
        ref = s.speed_ref_mps
        if speed_mps == speed_mps:
            if speed_order_mps < ref and speed_mps < ref - band:
                ref = max(speed_order_mps, speed_mps)
            elif speed_order_mps > ref and speed_mps > ref + band:
                ref = min(speed_order_mps, speed_mps)
        d = speed_order_mps - ref
        moving = abs(d) > step or ref != s.speed_ref_mps
        s.speed_ref_mps = ref + clip(d, -step, step)
    ref = s.speed_ref_mps
    ff = lerp_table(p.rpm_ff_speed_mps, p.rpm_ff_rpm, p.n_rpm_ff, ref)
    turn = (r_radps * p.hull_length_m / max(abs(speed_mps), 0.5) / p.turn_rate_full_nd
            if abs(r_radps + speed_mps) < math.inf else 0.0)
    ff *= 1.0 + p.speed_turn_gain * min(turn * turn, 1.0)
    held = moving or not abs(ref - speed_mps) <= p.speed_integrator_band_mps
    s.rpm_cmd = pid.update(s.speed_pid, p.speed_pid, ref, speed_mps, p.dt_s, ff, held)
    return s.rpm_cmd
