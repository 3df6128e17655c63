"""Heaviness observer: the flooding detector's estimate of unexplained weight and its growth.

The heave velocity w comes from the navigation (:mod:`subeps.firmware_py.nav`): the INS/DVL's
own where it is usable, so that a pitch or depth-gauge fault does not reach the observer. The
heave model identified by ``tools/heave_model.py``,

    ẇ = φᵀc + d,   φ = (u·q, u·w, w|w|, u²·δs*, u²·δb*, q|q|, w|q|, q|w|, v², r², v·r, v·p, p·r,
                        q̇),
    d = ΔW·g/(m − Z_ẇ),

(δ* the plane angle clipped at its stall angle; the last five the heave force and the
rigid-body coupling of a heeled turn, v the INS/DVL sway velocity, 0 without one; q̇ the
pitch-acceleration coupling, integrated by the observer as c·Δq per tick so that the gyro's
noise is not differentiated) leaves d,
the specific force of a weight ΔW the hydrodynamics do not explain. A flooding
compartment makes ΔW grow at the inflow rate, so d is modelled as a ramp (ḋ = r, ṙ = 0) and
estimated by a third-order Luenberger observer on w,

    dŵ/dt = φ(ŵ)ᵀc + d̂ + 3ω·e,   dd̂/dt = r̂ + 3ω²·e,   dr̂/dt = ω³·e,   e = w − ŵ,

all three poles at −ω: it tracks a ramp without lag, so the heaviness ΔŴ = d̂(m − Z_ẇ)/g and its
rate are what is in the compartment and how fast it comes in (a constant bias gives an offset
in ΔŴ but no rate). A change of w in one tick that no force could make
(``w_step_mps``) is a sensor step: carried over as an offset at once, then refined over
``step_refine_s`` while ŵ coasts on the model (one tick's difference holds two ticks' noise,
and a noise tick taken for a step would stay in the offset). An input that is not finite, a
plane beyond ±1 rad or an attitude beyond ±60° drops the estimate (counted); the next good
update starts afresh, and ``age_s`` counts from there (a stored ŵ from before a gap would
read the gap's change in w as a step).
"""

from __future__ import annotations

import json
import math
from collections import namedtuple
from pathlib import Path

from subeps.firmware_py.arith import clip
from subeps.firmware_py.record import F, ParameterError, Record, kernel

DATA_DIR = Path(__file__).with_name("data")
REGRESSORS = ("u*q", "u*w", "w*|w|", "u^2*stern_plane*", "u^2*sail_plane*", "q*|q|",
              "w*|q|", "q*|w|", "v^2", "r^2", "v*r", "v*p", "p*r", "qdot")
"""The heave model's regressors φ, in the order of its coefficients ``c`` and of the data file's
``regressors`` (``tools/heave_model.py`` fits them; δ* is the plane angle clipped at stall)."""
N_REGRESSORS = len(REGRESSORS)
TERM = namedtuple("HeaveTerm", ("u_q", "u_w", "w_absw", "uu_stern", "uu_sail", "q_absq",
                                "w_absq", "q_absw", "v_v", "r_r", "v_r", "v_p", "p_r",
                                "qdot"))(*range(N_REGRESSORS))
"""Named positions in ``c`` of the regressors (``c[TERM.u_q]`` is the u·q coefficient)."""

PARAMS = Record("heave_params", (
    F("c", "", "heave model coefficients of the REGRESSORS", shape=(N_REGRESSORS,)),
    F("stern_stall_rad", "rad", "stern-plane stall angle: its lift stops growing", lo=0.0),
    F("sail_stall_rad", "rad", "sail-plane stall angle", lo=0.0),
    F("tonnes_per_mps2", "t/(m/s²)", "heave inertia (m − Z_ẇ)/g in tonnes", lo=0.0),
    F("bandwidth_radps", "rad/s", "observer triple pole ω", lo=1e-6),
    F("w_step_mps", "m/s", "a change of the measured w in one tick beyond this is a sensor step",
      lo=0.0),
    F("step_refine_s", "s", "after a sensor step the observer coasts this long and takes the "
      "mean of w less ŵ over it as the rest of the step (one tick's difference carries two "
      "ticks' noise)", lo=0.0),
    F("innovation_max_mps", "m/s", "the observer's smoothed innovation beyond this: inconsistent",
      lo=0.0),
    F("innovation_filter_s", "s", "smoothing of the innovation", lo=0.0),
    F("coast_s", "s", "the INS/DVL lost for up to this: the observer coasts on its model",
      lo=0.0),
    F("resume_max_mps", "m/s", "w back after a gap within this of ŵ: the observer resumes warm "
      "(its estimate kept), else it settles afresh", lo=0.0),
    F("resume_settle_s", "s", "not judged this long after a warm resume", lo=0.0),
    F("step_gap_max_s", "s", "after a hold of w up to this long a change beyond w_step_mps is a "
      "sensor step (longer: the hull may have changed as much)", lo=0.0),
    F("bias_follow_s", "s", "for this long after a resume from a gap that settles afresh (not a "
      "warm one, not the first start) the sensor's offset follows the navigation's INS/DVL bias "
      "estimate (it learns a bias set in during the gap from the depth gauge)", lo=0.0),
    F("resume_gap_max_s", "s", "only a gap up to this long resumes warm (a longer one has "
      "changed the boat more than the estimate knows)", lo=0.0),
    F("tilt_min_cos", "1", "cosθ·cosφ at or below this: outside the heave model, the update is "
      "dropped", lo=0.0),
    F("plane_max_rad", "rad", "a plane feedback at or beyond this is implausible: the update is "
      "dropped", lo=0.0),
))

STATE = Record("heave_state", (
    F("w_hat", "m/s", "observer heave velocity"),
    F("w_last", "m/s", "the measured w of the last tick"),
    F("w_offset_mps", "m/s", "the sensor steps carried over: measured w less the hull's"),
    F("refine_s", "s", "time left in the window that refines a sensor step"),
    F("refine_sum_mps", "m/s", "sum over that window of w − ŵ"),
    F("refine_n", "", "ticks in it", "i8"),
    F("q_prev", "rad/s", "the pitch rate of the last tick (the q̇ term)"),
    F("d_hat", "m/s²", "unexplained specific force"),
    F("r_hat", "m/s³", "its rate"),
    F("started", "", "the observer runs", "?"),
    F("age_s", "s", "time since the observer (re)started"),
    F("heaviness_t", "t", "ΔŴ"),
    F("heaviness_rate_tps", "t/s", "dΔŴ/dt"),
    F("rejected", "", "updates dropped for implausible inputs", "i8"),
    F("w_steps", "", "sensor steps in w carried over", "i8"),
    F("innovation_mps", "m/s", "smoothed innovation w − ŵ"),
    F("inconsistent", "", "the measured w departs from what the model and ΔŴ explain", "?"),
    F("coasting", "", "no w to correct on: the model alone carries ŵ", "?"),
    F("resume", "", "the observer was stopped for a gap (a link loss): the next update takes "
      "w up again", "?"),
    F("since_resume_s", "s", "time since the last warm resume", init=1e9),
    F("resumes", "", "warm resumes after a gap", "i8"),
    F("coast_time_s", "s", "time the observer has coasted (0: it has a measurement)"),
    F("bias_c_last", "m/s", "the navigation's bias b̂ of the last tick while the offset follows "
      "it (NaN: it does not)", init=math.nan),
))


def load_params(p, vehicle: str = "suboff70", bandwidth_radps: float = 0.5,
                w_step_mps: float = math.inf, innovation_max_mps: float = math.inf,
                innovation_filter_s: float = 0.5, coast_s: float = 0.0,
                step_refine_s: float = 0.0, resume_max_mps: float = 0.0,
                resume_settle_s: float = 0.0, resume_gap_max_s: float = 0.0,
                step_gap_max_s: float = 0.0, bias_follow_s: float = 0.0,
                path: str | Path | None = None) -> dict:
    """Fill the observer's parameter record from ``heave_model_<vehicle>.json``."""
    f = Path(path) if path else DATA_DIR / f"heave_model_{vehicle}.json"
    m = json.loads(f.read_text())
    if (m.get("schema") != 5 or len(m.get("c", ())) != N_REGRESSORS
            or not m.get("heave_inertia_kg", 0.0) > 0.0):
        raise ParameterError(f"{f}: need schema 5, {N_REGRESSORS} coefficients c and a "
                             "positive heave_inertia_kg (re-run python -m "
                             "subeps.tools.heave_model)")
    if tuple(m.get("regressors", ())) != REGRESSORS:
        raise ParameterError(f"{f}: regressors must be {list(REGRESSORS)} in this order (the "
                             f"order of c), not {m.get('regressors')}")
    p["c"][:] = [float(a) for a in m["c"]]
    p["stern_stall_rad"] = float(m["stern_stall_rad"])
    p["sail_stall_rad"] = float(m["sail_stall_rad"])
    p["tonnes_per_mps2"] = float(m["heave_inertia_kg"]) / float(m["g_mps2"]) / 1e3
    p["bandwidth_radps"] = bandwidth_radps
    p["w_step_mps"] = w_step_mps
    p["innovation_max_mps"] = innovation_max_mps
    p["innovation_filter_s"] = innovation_filter_s
    p["coast_s"] = coast_s
    p["step_refine_s"] = step_refine_s
    p["resume_max_mps"] = resume_max_mps
    p["resume_settle_s"] = resume_settle_s
    p["resume_gap_max_s"] = resume_gap_max_s
    p["step_gap_max_s"] = step_gap_max_s
    p["bias_follow_s"] = bias_follow_s
    return m


@kernel
def reset(s) -> None:
    s.started = False
    s.innovation_mps = 0.0
    s.inconsistent = False
    s.d_hat = 0.0
    s.r_hat = 0.0
    s.age_s = 0.0
    s.heaviness_t = 0.0
    s.heaviness_rate_tps = 0.0
    s.refine_s = 0.0
    s.resume = False


@kernel
def suspend(s) -> None:
    """The firmware restarts after a gap in which the observer did not run (a link loss): the
    next update resumes it warm if w is where it was (a weight coming aboard does not go away
    in a gap; a cold restart waited ``settle_s`` again), else it settles afresh."""
    if s.started:
        s.resume = True
    else:
        reset(s)


@kernel
def update(s, p, dt: float, u: float, w: float, pitch: float, roll: float, q: float,
           stern_rad: float, sail_rad: float, v: float, r: float, p_roll: float,
           w_switched: bool = False, coast: bool = False, bias_c: float = 0.0,
           q_smooth: float = math.nan) -> bool:
    """One tick; False (and the estimate dropped) when an input is implausible.
    ``w_switched``: w comes from another source from this tick on (a step carried over);
    ``coast``: w is no measurement to correct on (the INS/DVL briefly lost, a held frame): ŵ,
    ΔŴ and its rate go on by the model alone. Once w is back (or after :func:`suspend`) the
    observer takes it up where it is, with the sensor's offset as it was: warm if it is within
    ``resume_max_mps`` of ŵ (the flood rule waits ``resume_settle_s``), else afresh (``age_s``
    from 0: the flood detector waits ``settle_s``). ``bias_c``: the vertical share of the bias of
    w's sensor as far as it is known (the navigation's INS/DVL bias b̂); a (re)start, or a
    resume that settles afresh, begins with the offset bias_c/(cosθ·cosφ), and the resume
    follows b̂ for ``bias_follow_s`` (the navigation learns a bias set in during a gap from
    the depth gauge). ``q_smooth``: a smoothed pitch rate for the terms other than
    u·q (q|q|, w|q|, q|w| and q̇), where q is one differenced from the INS pitch (the gyro out):
    in u·q, integrated, its noise does not add up; in the others it would (NaN: q itself)."""
    cp = math.cos(pitch) * math.cos(roll)
    qs = q_smooth if q_smooth == q_smooth else q
    if not (cp > p.tilt_min_cos and abs(stern_rad) < p.plane_max_rad
            and abs(sail_rad) < p.plane_max_rad
            and abs(u + w + q + cp + v + r + p_roll) < math.inf):
        s.rejected += 1
        reset(s)
        return False
    if not s.started:                         # the sensor's bias as the navigation has it
        s.w_hat = w
        s.w_last = w
        s.w_offset_mps = bias_c / cp
        s.bias_c_last = math.nan
        s.q_prev = qs
        s.d_hat = 0.0
        s.r_hat = 0.0
        s.started = True
        s.age_s = 0.0
        return True
    s.age_s += dt
    s.since_resume_s += dt
    if (s.coasting or s.resume) and not coast:   # w is back, from the same sensor: take it up
        # where it is, with its offset; after a short hold (a sample the validator held back)
        # a change from the last measurement beyond the step size is a sensor step, carried
        # into the offset below (taken as heave, a 0.3 m/s bias step the validator held for a
        # tick read as 10 t and blew the tanks: seed 25 run 2313); across a longer gap the
        # hull itself may have changed that much (0.2 m/s in a 2.9 s link loss: seed 24 run
        # 2489), and a change beyond resume_max_mps restarts the estimate instead
        held = not s.resume and s.coast_time_s <= p.step_gap_max_s
        step = w - s.w_last if held and abs(w - s.w_last) > p.w_step_mps else 0.0
        if (abs(w - step - s.w_hat) <= p.resume_max_mps
                and s.coast_time_s <= p.resume_gap_max_s):
            s.since_resume_s = 0.0
            s.resumes += 1
        else:
            s.age_s = 0.0
            if s.resume:                      # after a link loss afresh, with the sensor's
                s.w_offset_mps = bias_c / cp  # offset as the navigation has it now
                s.bias_c_last = bias_c
        s.w_hat = w - step
        s.w_last = w - step
        s.q_prev = qs
        s.refine_s = 0.0
        s.resume = False
    s.coasting = coast
    s.coast_time_s = s.coast_time_s + dt if coast else 0.0
    refining = False
    stepped = False
    if not coast:
        if w_switched or abs(w - s.w_last) > p.w_step_mps:   # no force moves a hull that fast:
            stepped = True
            s.w_hat += w - s.w_last           # a sensor step (a bias, the source changing) is
            s.w_offset_mps += w - s.w_last    # carried over, and the hull's w in the model is
            s.w_steps += 1                    # the measured one less it
            s.refine_s = p.step_refine_s
            s.refine_sum_mps = 0.0
            s.refine_n = 0
        elif s.refine_s > 0.0:                # the step's size from the mean over the window,
            s.refine_sum_mps += w - s.w_hat   # the model alone carrying ŵ meanwhile (4.5 cm/s
            s.refine_n += 1                   # of a 31 cm/s step left by one tick's noise read
            s.refine_s -= dt                  # as 11 t: seed 22 runs 286 and 7980)
            refining = True
            if s.refine_s <= 0.0:
                rest = s.refine_sum_mps / s.refine_n
                s.w_hat += rest
                s.w_offset_mps += rest
        s.w_last = w
    # settling afresh after a link loss, the offset follows b̂: a 0.42 m/s DVL bias set in
    # during a 2.2 s gap, taken as the hull's heave, read through u·w as 10 t and blew the
    # tanks (seed 38 run 1524); the navigation learns it from the depth gauge in about a second.
    # A step the navigation carries whole into b̂ is one the observer carries too (the same
    # size of change in one tick): not taken twice, nor while the observer refines one or
    # coasts (the learning increments of b̂ reach 0.1 m/s a tick, so its size tells no step).
    # Not at the first start: b̂ is then still converging on the sensor's initial bias, and its
    # error at the end of the window stayed in the offset (0.018 m/s: a false alarm, seed 45
    # run 5074)
    if s.bias_c_last == s.bias_c_last:
        if s.age_s >= p.bias_follow_s:
            s.bias_c_last = math.nan
        else:
            if not (stepped or coast or refining or s.refine_s > 0.0):
                s.w_offset_mps += (bias_c - s.bias_c_last) / cp
            s.bias_c_last = bias_c
    c = p.c
    wh = s.w_hat - s.w_offset_mps
    ds = clip(stern_rad, -p.stern_stall_rad, p.stern_stall_rad)
    db = clip(sail_rad, -p.sail_stall_rad, p.sail_stall_rad)
    f = (c[TERM.u_q] * u * q + c[TERM.u_w] * u * wh + c[TERM.w_absw] * wh * abs(wh)
         + (c[TERM.uu_stern] * ds + c[TERM.uu_sail] * db) * u * u
         + c[TERM.q_absq] * qs * abs(qs) + c[TERM.w_absq] * wh * abs(qs)
         + c[TERM.q_absw] * qs * abs(wh) + c[TERM.v_v] * v * v
         + c[TERM.r_r] * r * r + c[TERM.v_r] * v * r + c[TERM.v_p] * v * p_roll
         + c[TERM.p_r] * p_roll * r)
    dq = qs - s.q_prev                        # the q̇ term, integrated: c·Δq this tick
    s.q_prev = qs
    e = 0.0 if coast or refining else w - s.w_hat
    s.innovation_mps += dt / (p.innovation_filter_s + dt) * (e - s.innovation_mps)
    s.inconsistent = abs(s.innovation_mps) > p.innovation_max_mps
    om = p.bandwidth_radps
    s.w_hat += dt * (f + s.d_hat + 3.0 * om * e) + c[TERM.qdot] * dq
    s.d_hat += dt * (s.r_hat + 3.0 * om * om * e)
    s.r_hat += dt * om * om * om * e
    s.heaviness_t = s.d_hat * p.tonnes_per_mps2
    s.heaviness_rate_tps = s.r_hat * p.tonnes_per_mps2
    return True
