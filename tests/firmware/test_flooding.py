"""Flooding detection: the heaviness observer sees the water come in, manoeuvres and sensor
faults do not look like flooding, and the detection is early enough for the SOE's assumption.
Flown through the one runner on noisy sensors (the firmware estimates the heave velocity)."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from harness import after, fly

from subeps.firmware_py import heave
from subeps.firmware_py.firmware import Firmware
from subeps.firmware_py.record import kernel
from subeps.firmware_py.signals import Mode
from subeps.hil.loop import run
from subeps.hil.scenario import load_scenario
from subeps.sim.vehicle import load_vehicle
from subeps.tools.soe.spec import load_spec

HOLE_T = 20.0
RHO_T = 1.025           # t/m³ of sea water (vehicle file's ρ)


def _hole(area: float = 0.05, compartment: str = "mid") -> dict:
    return {"t_s": HOLE_T, "kind": "flooding", "hole_area_m2": area,
            "compartment": compartment}


def test_a_gap_in_the_plane_feedback_is_not_flooding():
    """Feedback lost for 20 s at 5 kn while the heave velocity changes by 0.1 m/s: the observer
    starts afresh after the gap instead of reading the change as a step of heaviness (read as
    one, it is 22.8 t and trips the detector)."""
    fw = Firmware("suboff70", 20, eps=False)
    p, s = fw.p["heave"], heave.STATE.new()[0]
    for _ in range(400):
        heave.update(s, p, 0.05, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for _ in range(400):
        assert not heave.update(s, p, 0.05, 5.0, 0.1, 0.0, 0.0, 0.0, math.nan, 0.0, 0.0, 0.0,
                                 0.0)
    peak = 0.0
    for _ in range(400):
        heave.update(s, p, 0.05, 5.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if s["age_s"] > 10.0:                      # the detector's settling time
            peak = max(peak, float(s["heaviness_t"]))
    assert s["rejected"] == 400 and peak < 8.0, peak



@kernel
def _peak_from(s, p, w, k0: int) -> float:
    """Fly the observer (``s``, ``p``: one-element arrays) on the still hull's heave velocities
    ``w`` at 5 m/s: the largest |heaviness| from tick ``k0`` on (compiled: 120 flights of 1000
    ticks called tick by tick from Python took 66 s of the suite)."""
    peak = 0.0
    for k in range(w.size):
        heave.update(s[0], p[0], 0.05, 5.0, w[k], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if k >= k0:
            peak = max(peak, abs(s[0].heaviness_t))
    return peak


def _peak_after_dvl_step(p, seed: int, bias: float, refine_s: float | None = None) -> float:
    """A DVL heave bias from tick 400 on a still hull at 5 m/s, the datasheet noise: the largest
    heaviness estimate from then on (``p``: the heave observer's parameters)."""
    pa = np.zeros(1, dtype=p.dtype)
    pa[0] = p
    if refine_s is not None:
        pa[0]["step_refine_s"] = refine_s
    w = np.random.default_rng(seed).normal(0.0, 0.02, 1000)
    w[400:] += bias
    return float(_peak_from(heave.STATE.new(), pa, w, 400))


def test_a_dvl_step_is_taken_over_whole_not_read_as_weight():
    """A DVL bias step is carried over from one tick's difference and then refined over the
    next second (the observer coasting meanwhile): over 40 noise seeds the heaviness estimate
    after a 0.3 m/s step is what it is without one. Carried over from the one tick alone, the
    two ticks' noise is left in the offset and read as tonnes (seed 22 run 286: 4.5 cm/s,
    11 t, an emergency blow), and so is every noise tick taken for a step."""
    p = Firmware("suboff70", 20, eps=False).p["heave"]

    def median_peak(bias: float, refine_s: float | None = None) -> float:
        return float(np.median([_peak_after_dvl_step(p, seed, bias, refine_s)
                                for seed in range(40)]))

    stepped = median_peak(0.3)
    assert stepped < median_peak(0.0) + 0.5
    assert stepped < 4.5
    assert median_peak(0.3, refine_s=0.0) > 6.0             # what the refinement takes out



def test_a_short_gap_resumes_the_observer_warm_and_a_step_in_it_is_an_offset():
    """A hull sinking ever faster (w growing at 0.01 m/s², 5 t unexplained): after a link loss
    (the firmware's suspend) the observer takes w up where it is with its weight estimate kept
    (the flood rule held only for ``resume_settle_s``) if w is within ``resume_max_mps`` of
    where it was, else it restarts its settling; after a one-tick hold of w (a sample the
    validator held back) a 0.3 m/s change is a sensor step and goes into the offset."""
    fw = Firmware("suboff70", 20, eps=False)
    p = fw.p["heave"]

    def tick(s, k: int, extra: float = 0.0, coast: bool = False) -> None:
        heave.update(s, p, 0.05, 5.0, 0.0005 * k + extra, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                     0.0, False, coast)

    def flown() -> tuple:
        s = heave.STATE.new()[0]
        for k in range(1200):
            tick(s, k)
        return s, float(s["heaviness_t"]), float(s["age_s"])

    s, before, age = flown()
    heave.suspend(s)
    tick(s, 1230)
    assert before > 4.0 and s["resumes"] == 1 and float(s["since_resume_s"]) < 0.1
    assert float(s["age_s"]) > age and float(s["heaviness_t"]) == pytest.approx(before, rel=0.1)
    s, before, _ = flown()
    heave.suspend(s)
    tick(s, 1230, 0.3)                                 # changed too much across the gap
    assert s["resumes"] == 0 and float(s["age_s"]) < 0.1 and float(s["w_offset_mps"]) == 0.0
    s, before, _ = flown()
    tick(s, 1200, coast=True)                          # one sample held back
    tick(s, 1201, 0.3)
    assert float(s["w_offset_mps"]) == pytest.approx(0.3, abs=0.02)
    assert float(s["heaviness_t"]) == pytest.approx(before, rel=0.1)
    cold = heave.STATE.new()[0]
    heave.suspend(cold)                                # never started: nothing to resume
    assert not cold["started"] and not cold["resume"]


def test_settling_afresh_after_a_gap_the_observer_takes_the_navigations_bias():
    """A still hull at 3.5 m/s whose INS/DVL w reads 0.42 m/s more after a link loss (a bias
    set in during the gap: seed 38 run 1524). The observer, restarted afresh, starts from the
    navigation's bias estimate and follows it while the navigation learns the bias from the
    depth gauge (here over 1 s): past the flood rule's 10 s settle its estimate stays within
    what the DVL's noise alone makes of it before the gap (4 t here, at the datasheet noise).
    Following nothing (``bias_follow_s`` 0), it takes the biased w for the hull's and reads it
    through u·w as 10-12 t. A further 0.3 m/s step 2 s into the window, carried whole by both
    the navigation and the observer, is taken once (twice, it read as 12 t and a false alarm
    in review); and at the first start the offset does not follow (the navigation's estimate
    of the sensor's initial bias is still converging)."""
    p = Firmware("suboff70", 20, eps=False).p["heave"]

    def fly(follow_s: float, step: float = 0.0):
        pa = np.zeros(1, dtype=p.dtype)
        pa[0] = p
        pa[0]["bias_follow_s"] = follow_s
        s = heave.STATE.new()[0]
        w = np.random.default_rng(1).normal(0.0, 0.02, 1400)
        est = np.zeros(w.size)
        for k in range(w.size):
            b = 0.0 if k < 600 else 0.42 * min((k - 600) / 20.0, 1.0)
            extra = step if k >= 640 else 0.0
            if k < 100:
                b = 0.01 * k / 100.0                  # converging on the initial bias
            if k == 600:
                heave.suspend(s)
            heave.update(s, pa[0], 0.05, 3.5, w[k] + (0.42 if k >= 600 else 0.0) + extra,
                         0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, False, b + extra)
            est[k] = s["heaviness_t"]
            if k == 599:
                at_gap = float(s["w_offset_mps"])
        assert s["resumes"] == 0                      # afresh, not warm
        return (np.abs(est[200:600]).max(), np.abs(est[800:]).max(), float(s["w_offset_mps"]),
                at_gap)

    before, after, offset, at_gap = fly(p["bias_follow_s"])
    assert after < before + 0.5 and offset == pytest.approx(0.42, abs=0.01)
    unfollowed = fly(0.0)
    assert unfollowed[1] > before + 5.0
    assert at_gap == unfollowed[3]                    # the start's offset did not follow b̂
    _, after, offset, _ = fly(p["bias_follow_s"], step=0.3)
    assert offset == pytest.approx(0.72, abs=0.03) and after < before + 1.0


def test_the_observers_guards_are_the_data_files():
    """An update beyond casualty_suboff70.toml's [heave_observer] tilt_min_cos (cosθ·cosφ) or
    plane_max_rad is dropped; inside them it is taken."""
    fw = Firmware("suboff70", 20, eps=False)
    p = fw.p["heave"]
    assert float(p["tilt_min_cos"]) == 0.5 and float(p["plane_max_rad"]) == 1.0

    def taken(pitch: float, plane: float) -> bool:
        s = heave.STATE.new()[0]
        return bool(heave.update(s, p, 0.05, 5.0, 0.0, pitch, 0.0, 0.0, plane, 0.0, 0.0, 0.0,
                                 0.0))

    assert taken(math.radians(59.0), 0.0) and not taken(math.radians(61.0), 0.0)
    assert taken(0.0, 0.99) and not taken(0.0, 1.0)
    p["tilt_min_cos"] = math.cos(math.radians(30.0))
    assert not taken(math.radians(31.0), 0.0)

def test_heave_model_file_is_of_the_vehicle_and_explains_the_manoeuvres():
    m = json.loads((heave.DATA_DIR / "heave_model_suboff70.json").read_text())
    assert m["vehicle_sha256"] == load_vehicle("suboff70").sha256, \
        "re-run python -m subeps.tools.heave_model"
    assert m["rms_residual_t"] < 1.0 and m["max_residual_steep_t"] < 4.0


def test_a_heave_model_with_its_regressors_reordered_is_an_error(tmp_path):
    """c is applied by position: a file whose regressors are in another order (or renamed) is
    refused, naming the file and the key."""
    from subeps.firmware_py.record import ParameterError

    m = json.loads((heave.DATA_DIR / "heave_model_suboff70.json").read_text())
    assert tuple(m["regressors"]) == heave.REGRESSORS
    p = heave.PARAMS.new()[0]
    heave.load_params(p, path=heave.DATA_DIR / "heave_model_suboff70.json")
    assert p["c"][heave.TERM.qdot] == m["c"][m["regressors"].index("qdot")]
    for regs in (m["regressors"][1:] + m["regressors"][:1], ["u*q"] * heave.N_REGRESSORS):
        bad = tmp_path / "heave_model_bad.json"
        bad.write_text(json.dumps({**m, "regressors": regs}))
        with pytest.raises(ParameterError, match=r"heave_model_bad\.json: regressors must be"):
            heave.load_params(heave.PARAMS.new()[0], path=bad)


@pytest.mark.parametrize("kn,z0", [(4.0, 60.0), (8.0, 150.0), (16.0, 250.0)])
def test_flooding_is_detected_early_and_the_estimate_is_the_water(kn, z0):
    """A 0.05 m² hole (the SOE's) is detected within the SOE's detection + reaction delay, with
    the estimated heaviness close to the water actually in the compartment at that moment."""
    spec = load_spec()
    rec = fly(speed_kn=kn, depth_m=z0, duration_s=HOLE_T + 25.0, seed=1,
              faults=[_hole(spec["flooding"]["hole_area_m2"])])
    ev = [e for e in rec.events if "casualty" in e]
    assert ev and ev[0]["casualty"] == "FLOODING"
    t_det = ev[0]["t_s"] - HOLE_T
    budget = spec["flooding"]["detection_delay_s"] + spec["flooding"]["reaction_delay_s"]
    assert 0.0 < t_det < budget, t_det
    k = int(np.searchsorted(rec.truth["t_s"], ev[0]["t_s"]))
    water_t = rec.truth["flood_water_m3_mid"][k] * RHO_T
    assert abs(rec.log["heaviness_t"][k] - water_t) < 4.0, (rec.log["heaviness_t"][k], water_t)
    # the rule's bound on a flood's growth (beyond it: no flood, the rule suspended) is well
    # above what the observer makes of the SOE's hole
    bound = Firmware("suboff70", 20, eps=False).p["flood"]["rate_max_tps_per_sqrt_m"]
    pre = after(rec, HOLE_T) & (rec.truth["t_s"] < ev[0]["t_s"])
    ratio = rec.log["heaviness_rate_tps"][pre] / (bound * np.sqrt(rec.truth["z_m"][pre]))
    assert ratio.max() < 0.8, ratio.max()


def test_the_growth_bound_is_above_the_largest_hole():
    """The flood rule's bound on the heaviness's growth, k·√depth, is at least 1.5 times what
    the SOE spec's hole lets in by the orifice law (C_d·A·√(2gz)·ρ, C_d from the vehicle file)."""
    spec, v = load_spec(), load_vehicle("suboff70")
    k = Firmware("suboff70", 20, eps=False).p["flood"]["rate_max_tps_per_sqrt_m"]
    cd = max(float(c["Cd"]) for c in tomllib.loads(Path(v.path).read_text())["compartment"])
    inflow = cd * spec["flooding"]["hole_area_m2"] * math.sqrt(2 * 9.81) * RHO_T
    assert k >= 1.5 * inflow and k <= 3.0 * inflow


def test_a_jam_to_rise_with_its_feedback_out_is_not_flooding():
    """The stern planes jam to rise while their feedback is out: the jammed plane's downward
    force, which the observer's servo model does not know, grows the heaviness faster than any
    hole of the SOE spec could at 34 m, so the flood rule is suspended, no blow is started, and
    the jam to rise is found once the feedback is back (taken for flooding, the emergency rise
    broached the boat: seed 34 run 70)."""
    rec = run(load_scenario(Path(__file__).parent / "data" / "jam_rise_feedback_out.toml"))
    ev = [e["casualty"] for e in rec.events if "casualty" in e]
    assert "FLOODING" not in ev and ev[-1] == "STERN_JAM_RISE", ev
    assert rec.truth["z_m"].min() > 5.0                               # no broach
    t = rec.log["t_s"]
    runaway = (t > 82.0) & (t < 84.3)
    assert rec.log["heaviness_t"][runaway].max() > 6.0              # it did read as heavy


def test_heaviness_tracks_the_inflow():
    """8 kn from 150 m, the plant held on its trim (no recovery): 20 s after the hole the
    estimate from the noisy INS/DVL heave velocity, log, gyro and plane feedback is within 10 % of
    the water mass and its rate within 10 % of the inflow (the ramp model follows without lag)."""
    from subeps.sim.sensors import CHANNELS, SensorSuite
    from subeps.sim.trim import trim_level

    v = load_vehicle("suboff70")
    fw = Firmware("suboff70", 20, eps=False)
    p, s = fw.p["heave"], heave.STATE.new()[0]
    tr = trim_level(v, 8.0, 150.0)
    x, u = tr.x.copy(), tr.u.copy()
    si, sens = v.state_index, SensorSuite(v, seed=5)
    ch = {n: i for i, n in enumerate(CHANNELS)}
    prev = 0.0
    for k in range(int(40.0 / 0.05)):
        if k * 0.05 >= HOLE_T:
            u[v.input_index["hole_area_m2_mid"]] = 0.05
        r = sens.measure(k, x).values
        heave.update(s, p, 0.05, r[ch["speed_mps"]], r[ch["w_mps"]], r[ch["pitch_rad"]],
                     r[ch["roll_rad"]], r[ch["q_radps"]], r[ch["stern_plane_rad"]],
                     r[ch["sail_plane_rad"]], r[ch["v_mps"]], r[ch["r_radps"]],
                     r[ch["p_radps"]])
        prev = x[si["flood_water_m3_mid"]]
        v.step_inplace(x, u, 0.05, 1)
    water_t = x[si["flood_water_m3_mid"]] * RHO_T
    inflow_tps = (x[si["flood_water_m3_mid"]] - prev) / 0.05 * RHO_T
    assert water_t > 20.0
    assert s["heaviness_t"] == pytest.approx(water_t, rel=0.1)
    assert s["heaviness_rate_tps"] == pytest.approx(inflow_tps, rel=0.1)


@pytest.mark.parametrize("kn,seed", [(4.0, 1), (12.0, 2), (18.0, 3)])
def test_hard_manoeuvres_with_noise_are_not_flooding(kn, seed):
    """Dive 120 m, slow and rise 160 m, then turn at full speed: no detection, and the
    estimated heaviness stays well below the threshold."""
    rec = fly(speed_kn=kn, depth_m=100.0, duration_s=380.0, seed=seed,
              orders=[{"t_s": 5.0, "depth_m": 220.0},
                      {"t_s": 120.0, "depth_m": 60.0, "speed_kn": 0.6 * kn},
                      {"t_s": 250.0, "heading_deg": 120.0, "speed_kn": kn}])
    assert not [e for e in rec.events if "casualty" in e]
    assert np.abs(rec.log["heaviness_t"][after(rec, 15.0)]).max() < 6.0


@pytest.mark.parametrize("channel,value", [
    ("sail_plane_rad", math.radians(3.0)), ("pitch_rad", math.radians(3.0)),
    ("depth_m", 2.5), ("q_radps", 0.009),
    ("w_mps", 0.05), ("w_mps", 0.09), ("w_mps", 0.3), ("w_mps", -0.3)])
def test_a_sensor_bias_is_an_offset_not_flooding(channel, value):
    """A bias that sets in at 16 kn is a step in a sensor, not a weight coming aboard. A bias on
    the sail-plane feedback or the gyro makes the model expect another force: a steady offset
    that does not grow. Pitch and depth-gauge biases do not reach the observer (it reads the
    INS/DVL heave velocity). A DVL heave bias beyond the observer's step size is carried over
    as a sensor step; a smaller one the observer cannot follow at once (its innovation is too
    large to judge a weight on). None is flooding: no detection, and afterwards the estimate is
    below the detection threshold and not growing."""
    rec = fly(speed_kn=16.0, depth_m=100.0, duration_s=200.0, seed=9,
              faults=[{"t_s": 30.0, "kind": "sensor_bias", "channel": channel,
                       "value": value, "duration_s": math.inf}])
    assert not [e for e in rec.events if "casualty" in e]
    late = after(rec, 150.0)
    assert np.abs(rec.log["heaviness_t"][late]).max() < 8.0
    assert abs(rec.log["heaviness_rate_tps"][late].mean()) < 0.05


def test_flooding_recovery_from_the_old_counter_example():
    """6 kn from 200 m, where blowing everything pitched the bow down to -40° and the boat
    sank: the firmware detects, runs the SOE's emergency rise and surfaces within the pitch
    band, bow up first (the forward group blows, the aft one vents)."""
    rec = fly(speed_kn=6.0, depth_m=200.0, duration_s=150.0, seed=2, faults=[_hole()])
    z = rec.truth["z_m"]
    assert z.max() < 300.0 and z.min() < 15.0
    rise = rec.log["mode"] == Mode.RECOVERY
    pitch = np.degrees(rec.truth["theta_rad"][rise])
    assert pitch.max() < 36.0 and pitch.min() > -10.0, (pitch.max(), pitch.min())
    log = rec.log[rise]
    assert log["blow_fwd"][0] == 1.0 and log["blow_aft"][0] == 0.0 and log["vent_aft"][0] == 1.0
    assert log["blow_aft"].max() == 1.0                 # the stern blows once the bow is up


@pytest.mark.parametrize("bias", [0.0, 0.3])
def test_a_dvl_dropout_in_a_pull_out_is_coasted_not_flooding(bias):
    """The INS/DVL lost for 5 s as the boat pulls out of a dive at 14 kn (the depth-gauge
    estimate of w lags the pull-out's heave acceleration): the observer coasts on its model,
    and takes the DVL up again with the sensor's bias still carried over as an offset — a bias
    dropped on the way would read as some 10 t of weight for the rest of the run."""
    faults = [{"t_s": 100.0, "kind": "sensor_dropout", "channel": "w_mps", "duration_s": 5.0}]
    if bias:
        faults.append({"t_s": 20.0, "kind": "sensor_bias", "channel": "w_mps", "value": bias,
                       "duration_s": math.inf})
    rec = fly(speed_kn=14.0, depth_m=100.0, duration_s=220.0, seed=5, faults=faults,
              orders=[{"t_s": 40.0, "depth_m": 200.0}])
    assert not [e for e in rec.events if "casualty" in e]
    late = after(rec, 110.0)
    assert np.abs(rec.log["heaviness_t"][late]).max() < 6.0
