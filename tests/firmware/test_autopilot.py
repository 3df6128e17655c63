"""The autopilot flies the suboff70 plant through the one runner, on its own estimates from
noisy sensors: depth changes, heading, speed without overshoot, no limit cycle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from harness import after, fly

from subeps.firmware_py import nav
from subeps.firmware_py.firmware import Firmware
from subeps.firmware_py.signals import KNOT_MPS


@pytest.mark.parametrize("kn,order", [(5, 125.0), (15, 200.0), (20, 40.0)])
def test_depth_change_settles_on_the_order(kn, order):
    """At 5 kn the planes are weak (lift ∝ U²): the change is slower and is given 600 s."""
    rec = fly(speed_kn=kn, duration_s=600.0 if kn < 8 else 400.0,
              orders=[{"t_s": 5.0, "depth_m": order}])
    z = rec.truth["z_m"]
    assert abs(z[-1] - order) < 2.0
    assert np.max(np.abs(z[-400:] - order)) < 2.0                   # held over the last 20 s
    overshoot = (z.max() - order) if order > 100 else (order - z.min())
    assert overshoot < 15.0
    assert abs(rec.truth["u_mps"][-1] - kn * KNOT_MPS) < 0.05 * kn * KNOT_MPS


def test_heading_and_speed_orders():
    rec = fly(speed_kn=10, duration_s=300.0,
              orders=[{"t_s": 5.0, "heading_deg": 30.0, "speed_kn": 14.0}])
    assert abs(math.degrees(rec.truth["psi_rad"][-1]) - 30.0) < 1.0
    assert abs(rec.truth["u_mps"][-1] / KNOT_MPS - 14.0) < 0.3
    assert np.max(np.abs(rec.truth["z_m"] - 100.0)) < 5.0          # turning loses no depth


@pytest.mark.parametrize("kn0,kn1", [(5, 18), (12, 18), (8, 15), (18, 10)])
def test_speed_changes_do_not_overshoot_the_order(kn0, kn1):
    """The EPS limits the speed *order*: the loop must not carry the boat past it (the
    stepped order of a PI loop overshot by up to 1.8 kn, past the SOE's speed cliff)."""
    rec = fly(speed_kn=kn0, duration_s=400.0, orders=[{"t_s": 5.0, "speed_kn": kn1}])
    u = rec.truth["u_mps"] / KNOT_MPS
    if kn1 > kn0:
        assert u.max() < kn1 + 0.2
    else:
        assert u.min() > kn1 - 0.3
    assert abs(u[-1] - kn1) < 0.1


@pytest.mark.parametrize("kn", [10.0, 12.0, 14.0])
def test_depth_hold_after_a_change_has_no_limit_cycle(kn):
    """A 10 m change at 10-14 kn settles and stays settled (one depth-loop gain for all speeds
    grew into a limit cycle of 8.5° pitch and 5.6 m depth peak to peak at 10 kn)."""
    rec = fly(speed_kn=kn, duration_s=600.0, orders=[{"t_s": 5.0, "depth_m": 110.0}])
    tail = after(rec, 450.0)
    z, th = rec.truth["z_m"][tail], rec.truth["theta_rad"][tail]
    assert np.ptp(z) < 0.5 and abs(z.mean() - 110.0) < 1.0
    assert np.degrees(np.ptp(th)) < 1.0


def test_the_depth_rate_is_estimated_not_read():
    """The firmware is fed no true velocity: its depth rate comes from the depth gauge, log,
    attitude and INS/DVL. In a dive it follows the true ż to a few cm/s."""
    rec = fly(speed_kn=12, duration_s=200.0, orders=[{"t_s": 5.0, "depth_m": 160.0}])
    t = rec.truth
    zd_true = (-t["u_mps"] * np.sin(t["theta_rad"])
               + t["v_mps"] * np.cos(t["theta_rad"]) * np.sin(t["phi_rad"])
               + t["w_mps"] * np.cos(t["theta_rad"]) * np.cos(t["phi_rad"]))
    est = rec.log["depth_rate_est_mps"]
    settled = after(rec, 10.0)
    assert zd_true[settled].max() > 0.5                              # a real dive
    assert np.sqrt(np.mean((est - zd_true)[settled] ** 2)) < 0.03



@pytest.mark.parametrize("bias", [0.3, -0.3])
def test_a_dvl_bias_step_is_not_depth_rate(bias):
    """A DVL heave bias of ±0.3 m/s setting in at once in a dive: no force moves the hull that
    fast, so the navigation filter takes the step into its DVL-bias estimate and the depth rate
    stays within 5 cm/s of the truth (taken as heave, it was 0.3 m/s off for seconds and moved
    the planes: seed 22 run 286)."""
    rec = fly(speed_kn=12, duration_s=120.0, orders=[{"t_s": 5.0, "depth_m": 160.0}],
              faults=[{"t_s": 60.0, "kind": "sensor_bias", "channel": "w_mps", "value": bias,
                       "duration_s": math.inf}])
    t = rec.truth
    zd_true = (-t["u_mps"] * np.sin(t["theta_rad"])
               + t["v_mps"] * np.cos(t["theta_rad"]) * np.sin(t["phi_rad"])
               + t["w_mps"] * np.cos(t["theta_rad"]) * np.cos(t["phi_rad"]))
    err = np.abs(rec.log["depth_rate_est_mps"] - zd_true)[after(rec, 58.0)]
    assert zd_true[after(rec, 58.0)].max() > 0.5                   # still diving at the step
    assert err.max() < 0.05, err.max()


def test_a_dvl_change_across_a_restart_is_not_a_step():
    """The navigation filter compares the DVL with its last tick only while it runs: after a
    restart (a link loss) the heave velocity may have changed by anything, and that is no bias
    step; a step while it runs goes into the bias, and the bias estimate outlasts the restart
    (a sensor's bias does not end with a link loss). The bias may have changed in the gap too
    (``dvl_bias_gap_mps``): the change across the restart is split by the variances, mostly
    heave (the depth gauge then tells the two apart)."""
    p, s = Firmware("suboff70", 20, eps=False).p["nav"], nav.STATE.new()[0]

    def tick(w: float) -> None:
        nav.update(s, p, 0.05, 100.0, True, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0, w, True)

    for _ in range(100):
        tick(0.0)
    tick(0.3)
    assert s["dvl_steps"] == 1 and abs(float(s["bias_mps"]) - 0.3) < 0.05
    nav.reset(s, p, 100.0, 0.0)
    assert float(s["bias_mps"]) == pytest.approx(0.3, abs=0.05)
    tick(-0.3)
    assert s["dvl_steps"] == 1 and 0.3 - 0.15 * 0.6 < float(s["bias_mps"]) < 0.3


def test_a_depth_gauge_step_is_an_offset_even_when_held_back():
    """A depth gauge jumping 4 m on a boat at constant depth, held back by the validator for
    six ticks (held values, not fresh): the step goes into the gauge's offset, ẑ stays at the
    true depth; the step back ends the offset. A descent at 1 m/s (20 m in 20 s, pitch -5.7°
    at 10 m/s) is motion, not a step."""
    p, s = Firmware("suboff70", 20, eps=False).p["nav"], nav.STATE.new()[0]

    def tick(z: float, new: bool = True, th: float = 0.0, u: float = 5.0) -> None:
        nav.update(s, p, 0.05, z, True, th, 0.0, u, 0.0, 0.0, 0.0, 0.0, True, 0.0, True, new)

    for _ in range(100):
        tick(100.0)
    for _ in range(6):
        tick(100.0, new=False)
    tick(96.0)
    assert s["depth_steps"] == 1 and float(s["depth_offset_m"]) == pytest.approx(-4.0, abs=0.05)
    for _ in range(100):
        tick(96.0)
    assert float(s["z_m"]) == pytest.approx(100.0, abs=0.05)
    tick(100.0)
    assert s["depth_steps"] == 2 and abs(float(s["depth_offset_m"])) < 0.05
    th = -math.asin(0.1)
    for k in range(400):
        tick(100.0 + 0.05 * (k + 1), th=th, u=10.0)
    assert s["depth_steps"] == 2 and float(s["z_m"]) == pytest.approx(120.0, abs=0.5)


def test_the_loops_pitch_is_the_gyro_less_its_bias():
    """A pitch gyro reading +0.006 rad/s on a level boat: taken raw, the loops' complementary
    filter (5 s) would carry 1.7° of pitch error; flown less the smoothed bias estimate it is
    under 0.3° within a minute. A bias-free gyro leaves the loops' pitch rate exactly the
    filtered gyro (the dead band)."""
    p = Firmware("suboff70", 20, eps=False).p["nav"]
    rng = np.random.default_rng(3)
    for bias in (0.006, 0.0):
        s = nav.STATE.new()[0]
        for _ in range(1200):
            q = bias + rng.normal(0.0, 0.0009)
            nav.update(s, p, 0.05, 100.0, True, rng.normal(0.0, 0.0017), 0.0, 5.0, q, 0.0,
                       0.0, 0.0, True, 0.0)
        if bias:
            assert abs(float(s["theta_rad"])) < math.radians(0.3)
            assert abs(float(s["q_radps"])) < 0.001
        else:
            assert float(s["q_bias_loop_radps"]) != 0.0
            assert abs(float(s["q_bias_loop_radps"])) < p["loop_gyro_bias_deadband_radps"]


def test_a_roll_gyro_bias_is_estimated_and_flagged():
    """A roll gyro reading 0.005 rad/s on a boat that does not roll: the filter flags the roll
    gyro and the INS roll as disagreeing while the bias is new, and takes it out (``p_hull``
    back near zero) within a minute; a true roll rate, the roll following it, is no bias."""
    p = Firmware("suboff70", 20, eps=False).p["nav"]
    s = nav.STATE.new()[0]
    flagged = False
    for _ in range(1200):
        nav.update(s, p, 0.05, 100.0, True, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0, True, 0.005)
        flagged = flagged or bool(s["roll_inconsistent"])
    assert flagged and abs(float(s["p_bias_radps"]) - 0.005) < 0.0005
    assert abs(float(s["p_hull_radps"])) < 0.0005 and not s["attitude_inconsistent"]
    s = nav.STATE.new()[0]
    for k in range(1200):
        nav.update(s, p, 0.05, 100.0, True, 0.0, 0.002 * k * 0.05, 5.0, 0.0, 0.0, 0.0, 0.0,
                   True, 0.002)
        assert not s["roll_inconsistent"]
    assert abs(float(s["p_bias_radps"])) < 0.0002


def test_while_the_pitch_gyro_disagrees_the_heave_q_is_the_ins_one():
    """A +0.006 rad/s pitch-gyro bias, taken out over 60 s, ends on a level boat (seed 42 run
    5868): q less the bias estimate then reads low until the filter has followed, 0.047 rad
    summed over 30 s (at 6 m/s, 0.28 m/s of heave through u·q). While the gyro and the INS
    pitch disagree, and ``ins_rates_hold_s`` after, the heaviness observer's q is the INS-derived
    one: summed over the same 30 s it is within 0.02 rad of the INS pitch's change (zero),
    through a tick without a current INS attitude (dead reckoning: the hold goes on) and nine
    with the heading held (no fresh sample: the gyro that tick, not a stale derived rate).
    A gyro without a bias never hands over."""
    p = Firmware("suboff70", 20, eps=False).p["nav"]
    dt = 0.05
    for bias0 in (0.006, 0.0):
        rng = np.random.default_rng(5)
        s = nav.STATE.new()[0]
        sum_q = 0.0
        handed = False
        for k in range(1800):
            bias = bias0 if k < 1200 else 0.0
            psi = math.nan if 1280 <= k < 1289 else 1.0 + rng.normal(0.0, 0.0017)
            nav.update(s, p, dt, 100.0, True, rng.normal(0.0, 0.0017), 0.0, 6.0,
                       bias + rng.normal(0.0, 0.0009), 0.0, 0.0, 0.0, True, 0.0, k != 1260,
                       True, psi)
            if k == 1260 or 1280 <= k < 1289:
                assert not s["hull_rates_from_ins"]
            elif bias0 and 1240 <= k < 1500:
                assert s["hull_rates_from_ins"]
            if s["hull_rates_from_ins"]:
                handed = True
                assert float(s["q_hull_radps"]) == float(s["q_ins_radps"])
            if k >= 1200:
                sum_q += float(s["q_hull_radps"]) * dt
        assert handed == bool(bias0)
        assert abs(sum_q) < 0.02
        assert not s["hull_rates_from_ins"]


def test_after_a_gap_the_navigation_learns_a_dvl_bias_from_the_depth_gauge():
    """A boat holding 35 m at 3.5 m/s whose INS/DVL w reads 0.42 m/s more after a link loss (a
    bias set in during the gap: seed 38 run 1524). The restart adds ``dvl_bias_gap_mps`` to the
    bias variance, so the depth gauge tells bias from heave: within 3 s the bias estimate is
    within 0.05 m/s of it and the depth rate within 0.05 m/s of zero. With the variance as
    before the gap (σ 2 mm/s) the jump was heave: 0.4 m/s of depth rate, learnt over 40 s."""
    p = Firmware("suboff70", 20, eps=False).p["nav"]
    dt = 0.05
    for gap in (float(p["dvl_bias_gap_mps"]), 0.0):
        pa = np.zeros(1, dtype=p.dtype)
        pa[0] = p
        pa[0]["dvl_bias_gap_mps"] = gap
        rng = np.random.default_rng(2)
        s = nav.STATE.new()[0]
        for k in range(1260):
            if k == 1200:
                nav.reset(s, pa[0], 35.0, 0.0)
            w = rng.normal(0.0, 0.02) + (0.42 if k >= 1200 else 0.0)
            nav.update(s, pa[0], dt, 35.0 + rng.normal(0.0, 0.05), True, 0.0, 0.0, 3.5, 0.0,
                       0.0, 0.0, w, True, 0.0, True, True, 1.0)
        if gap:
            assert abs(float(s["bias_mps"]) - 0.42) < 0.05
            assert abs(float(s["depth_rate_mps"])) < 0.05
        else:
            assert abs(float(s["depth_rate_mps"])) > 0.2


def test_an_ins_pitch_step_is_an_offset_and_a_fast_pitch_is_not():
    """The INS pitch jumping 1.7° in one tick with a still gyro is a sensor step: carried over
    as an offset, the gyro's bias estimate untouched and the two consistent; a boat pitching at
    0.15 rad/s, the gyro showing it, takes no step."""
    p = Firmware("suboff70", 20, eps=False).p["nav"]
    s = nav.STATE.new()[0]
    for k in range(600):
        th = 0.03 if k >= 200 else 0.0
        nav.update(s, p, 0.05, 100.0, True, th, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0, True, 0.0)
        assert not s["attitude_inconsistent"]
    assert s["attitude_steps"] == 1 and float(s["pitch_offset_rad"]) == pytest.approx(0.03)
    assert abs(float(s["q_bias_radps"])) < 1e-4
    s = nav.STATE.new()[0]
    for k in range(100):
        nav.update(s, p, 0.05, 100.0, True, 0.15 * 0.05 * k, 0.0, 5.0, 0.15, 0.0, 0.0, 0.0,
                   True, 0.0)
    assert s["attitude_steps"] == 0

@pytest.mark.parametrize("kn", [4.0, 8.0, 12.0, 18.0])
def test_depth_keeping_spares_the_planes(kn):
    """With the default sensor noise the stern-plane command chattered by ±2° at 20 Hz: rms
    commanded plane rate ≤ 1°/s with the depth held within 0.5 m rms."""
    rec = fly(speed_kn=kn, depth_m=100.0, duration_s=300.0, seed=11)
    keep = after(rec, 30.0)
    for plane in ("stern_plane_cmd_rad", "sail_plane_cmd_rad"):
        rate = np.degrees(np.diff(rec.log[plane][keep])) / rec.dt
        assert np.sqrt(np.mean(rate ** 2)) <= 1.0, plane
    assert np.sqrt(np.mean((rec.truth["z_m"][keep] - 100.0) ** 2)) <= 0.5


@pytest.mark.parametrize("kn", [6.0, 10.0, 12.0, 14.0, 16.0])
@pytest.mark.parametrize("dz", [50.0, -50.0])
def test_a_depth_change_has_at_most_one_small_pitch_overshoot(kn, dz):
    """A depth change rang in pitch (three or four ±2° swings) and overshot the order by 5-7 m:
    now at most one pitch overshoot of ≤ 1° past level."""
    rec = fly(speed_kn=kn, depth_m=150.0, duration_s=500.0, seed=12,
              orders=[{"t_s": 5.0, "depth_m": 150.0 + dz}])
    th = np.degrees(rec.truth["theta_rad"])
    main = int(np.argmax(np.abs(th)))
    rest = th[main:] * -np.sign(th[main])                # > 0: past level, the other way
    assert rest.max() <= 1.0
    sides = np.sign(rest[np.abs(rest) > 0.5])
    assert np.count_nonzero(np.diff(sides)) <= 2         # out past level once and back
    z = rec.truth["z_m"]
    assert (z.max() - (150.0 + dz) if dz > 0 else (150.0 + dz) - z.min()) < 2.0


def test_a_hard_turn_costs_little_speed_and_no_overshoot():
    """A 140° turn at 12.6 kn: the turn's drag slowed the boat by 2.5 kn with the feed-forward on
    the reference only (at the deep limit the SOE's boundary falls ~6 m per knot). The
    feed-forward raised with the squared yaw rate keeps the loss under 2 kn, and the boat does
    not run past its order afterwards."""
    rec = fly(speed_kn=12.6, depth_m=200.0, duration_s=200.0, seed=3,
              orders=[{"t_s": 10.0, "heading_deg": 150.0}])
    kn = rec.truth["u_mps"][after(rec, 10.0)] / KNOT_MPS
    assert kn.min() > 10.6 and kn.max() < 12.9


def test_the_rates_come_from_the_ins_attitude_while_the_gyros_are_out():
    """A boat pitching up at 0.3°/s in a 1.1°/s turn at 17° of heel, the INS attitude noisy
    (σ 0.1°), its heading crossing 360° and its pitch stepping 1.7° (a bias) in the gap: while
    the rate gyros are out (NaN) the navigation takes p, q and r from the INS attitude's change,
    mapped to the body (on average to within 0.02°/s, smoothed); the unsmoothed q sums to the
    INS pitch's change less the step (its differenced noise does not add up); and when the
    gyros come back the change of pitch across the gap is neither a gyro step nor an INS step."""
    p = Firmware("suboff70", 20, eps=False).p["nav"]
    s = nav.STATE.new()[0]
    rng = np.random.default_rng(7)
    dt, thd, psd, phi, psi0 = 0.05, 0.005, 0.02, 0.3, 2 * math.pi - 0.8
    sum_q = sum_true = 0.0
    err = []
    for k in range(1400):
        th = thd * k * dt
        pt, qt = -psd * math.sin(th), thd * math.cos(phi) + psd * math.cos(th) * math.sin(phi)
        rt = -thd * math.sin(phi) + psd * math.cos(th) * math.cos(phi)
        out = 600 <= k < 1000
        gyro = (math.nan, math.nan, math.nan) if out else (qt, rt, pt)
        bias = 0.03 if k >= 800 else 0.0
        nav.update(s, p, dt, 100.0, True, th + bias + rng.normal(0.0, 0.0017),
                   phi + rng.normal(0.0, 0.0017), 5.0, gyro[0], gyro[1], 0.0, 0.0, True,
                   gyro[2], True, True,
                   (psi0 + psd * k * dt + rng.normal(0.0, 0.0017)) % (2 * math.pi))
        if out:
            assert s["rates_from_ins"]
            sum_q += float(s["q_hull_radps"]) * dt
            sum_true += qt * dt
            if k > 650 and not 800 <= k < 850:
                err.append((float(s["p_hull_radps"]) - pt, float(s["q_radps"]) - qt,
                            float(s["r_hull_radps"]) - rt))
        else:
            assert not s["rates_from_ins"]
    err = np.array(err)
    assert (np.abs(err).max(axis=0) < 0.0025).all()
    assert (np.abs(err.mean(axis=0)) < 0.0003).all()
    assert abs(sum_q - sum_true) < 0.01
    assert s["gyro_steps"] == 0 and s["attitude_steps"] == 0


def test_a_reference_the_boat_has_not_reached_is_brought_to_the_boat_first():
    """A turn slowed a boat to 13.4 kn under a 16.5 kn speed reference; the EPS then cut the
    order to 13.5 kn. Ramped down from 16.5 kn at ``speed_accel_mps2`` (~45 s), the reference
    kept the shaft at full ahead while the boat gained 1.6 kn past the SOE's speed cliff (seed
    46 run 7575). Once the boat is more than ``speed_integrator_band_mps`` short of it, it
    starts from the boat's speed, no nearer the order than the boat is; at an order between the
    two it is the order at once; and the integrator does not wind up on the tick it jumps. The
    same upward. Within the band (the speed log's noise) it ramps."""
    from subeps.firmware_py import autopilot as A
    p = Firmware("suboff70", 20, eps=False).p["autopilot"]
    step = float(p["speed_accel_mps2"] * p["dt_s"])
    for ref, boat, order, after_tick in (
            (16.5, 13.4, 13.0, 13.4 - step / KNOT_MPS),   # boat between: from the boat's speed
            (16.5, 13.4, 13.5, 13.5),                     # order between: the order
            (10.0, 12.0, 14.0, 12.0 + step / KNOT_MPS),   # upward: from the boat's speed
            (10.0, 12.0, 11.0, 11.0),
            (16.5, 17.0, 13.5, 16.5 - step / KNOT_MPS),   # the boat past the reference: ramp
            (14.0, 13.6, 13.0, 14.0 - step / KNOT_MPS)):  # within the band: ramp
        s = A.STATE.new()[0]
        A.reset(s, p, 100.0, ref * KNOT_MPS)
        i0 = float(s["speed_pid"]["integral"])
        A.speed_stage(s, p, order * KNOT_MPS, boat * KNOT_MPS)
        assert s["speed_ref_mps"] / KNOT_MPS == pytest.approx(after_tick, abs=1e-9), (ref, boat)
        assert abs(float(s["speed_pid"]["integral"])) <= abs(i0) + 1e-12
