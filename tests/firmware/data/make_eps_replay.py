"""How ``eps_replay.npz`` was made: the pre-port EPS's outputs on recorded inputs.

The file pins the compiled EPS (``firmware_py/eps.py``) to the Python EPS it replaced: the
inputs of six segments of closed-loop runs of the old firmware against the plant (the recorded
``measure``/``limit_*``/``guard_pitch_order`` arguments of each tick and the override requests),
rounded to float32 and with faults injected (non-finite measurements and orders, a zero dt), and
the old EPS's outputs on them. It was run in two steps against a checkout of the firmware before
the port (commit 70fe795 of branch ``fw``; its EPS modules are those of de86928)::

    PYTHONPATH=<old checkout as subeps> python make_eps_replay.py record recorded.npz
    PYTHONPATH=<old checkout as subeps> python make_eps_replay.py golden recorded.npz eps_replay.npz

The old status is converted to the meaning the ICD gives it (``signals.EPS_STATUS``): limit
bits as ``EpsLimit``, convergence bits as ``EpsChannel`` (the speed channel counts as converged
when its lower limit needed no solve: the table's lower speed limit is 0), ``iterations`` the
largest count of the tick's solves; and the old EPS converts knots with ``signals.KNOT_MPS``
(1852/3600 m/s) instead of its own 0.514444. The new EPS then gives the same outputs bit for bit
(``test_eps_replay.py``).
"""

from __future__ import annotations

import hashlib
import math
import sys
from pathlib import Path

import numpy as np

KNOT_MPS = 1852.0 / 3600.0
DT = 0.05
INPUTS = ("z", "zd", "th", "q", "u", "dt", "speed_order", "depth_order", "guard_in", "pitch_in")
OUTPUTS = ("speed_cmd", "depth_cmd", "guard_out", "pitch_out", "active_limits",
           "speed_margin_mps", "depth_margin_m", "pitch_margin_rad", "trim_speed_mps",
           "trim_depth_m", "trim_pitch_rad", "speed_requested_mps", "depth_requested_m",
           "pitch_requested_rad", "speed_limited_mps", "depth_limited_m", "pitch_limited_rad",
           "converged", "iterations", "speed_hi_mps", "speed_lo_mps", "depth_hi_m", "depth_lo_m",
           "pitch_hi_rad", "pitch_lo_rad", "z_max_m", "z_min_m", "interventions")
SAMPLE_EVERY = 20
# segment: (recorded run, ticks, SOE table, extra override requests (tick, kind), injections)
SEGMENTS = {
    "deep_order_15kn": ("deep_order_15kn", 1000, "real", (), ()),
    "speed_at_depth": ("speed_at_depth", 1000, "real", (), ()),
    "pitch_order_guard": ("pitch_order_guard", 1000, "synthetic", (), ()),
    "pitch_limit": ("pitch_limit", 1000, "synthetic", (), ()),
    "override_depth": ("override_depth", 1000, "synthetic", ((800, 2),), ()),
    "faults": ("noisy_mixed", 1000, "real", ((300, 1), (320, 1), (330, 1), (600, 2)),
               ((150, "z"), (151, "zd"), (200, "u"), (201, "u"), (250, "th"), (260, "q"),
                (300, "speed_order"), (350, "depth_order"), (400, "pitch_in"),
                (450, "dt"), (500, "all"))),
}


def digest(out: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(out, dtype="<f8").tobytes()).hexdigest()


def _old_status(eps, z: float, lo_at_refresh: list) -> list:
    """The old EPS's status in the ICD's meaning (module docstring)."""
    from subeps.firmware_py.eps import STATUS_FIELDS

    st = dict(zip(STATUS_FIELDS, eps.status.tolist(), strict=True))
    old_bits = ((1, 4), (2, 8), (4, 16), (8, 32), (16, 1), (32, 2), (64, 64))
    bits = sum(new for old, new in old_bits if int(st["active_bits"]) & old)
    if eps._due(2):
        lo_at_refresh[0] = eps._speed_limits(z)[0]
    conv = 0
    if eps.speed.upper.converged and (lo_at_refresh[0] <= 0.0 or eps.speed.lower.converged):
        conv |= 1
    if eps.depth.upper.converged and eps.depth.lower.converged:
        conv |= 2
    if eps.pitch.upper.converged and eps.pitch.lower.converged:
        conv |= 4
    it = 0
    if eps._due(0):
        it = max(it, eps.depth.upper.iterations, eps.depth.lower.iterations)
    if eps._due(1):
        it = max(it, eps.pitch.upper.iterations, eps.pitch.lower.iterations)
    if eps._due(2):
        it = max(it, eps.speed.upper.iterations)
        if eps._speed_limits(z)[0] > 0.0:
            it = max(it, eps.speed.lower.iterations)
    g = st.get
    return [bits, g("speed_margin_mps"), g("depth_margin_m"), g("pitch_margin_rad"),
            g("speed_trim_mps"), g("depth_trim_m"), g("pitch_trim_rad"), g("speed_order_mps"),
            g("depth_order_m"), g("pitch_order_rad"), g("speed_cmd_mps"), g("depth_cmd_m"),
            g("pitch_cmd_rad"), conv, it, g("speed_hi_mps"), g("speed_lo_mps"),
            g("depth_hi_m"), g("depth_lo_m"), g("pitch_hi_rad"), g("pitch_lo_rad"),
            g("z_max_m"), g("z_min_m"), g("interventions")]


def golden(recorded: str, out_path: str) -> None:
    import subeps.firmware_py.eps as old

    old.KNOT = KNOT_MPS
    rec = np.load(recorded)
    tables = {"real": "firmware_py/data/soe/suboff70.json",
              "synthetic": "tests/firmware/data/soe_synthetic.json"}
    root = Path(old.__file__).resolve().parents[1]
    data = {}
    for name, (run, n, soe, extra, faults) in SEGMENTS.items():
        r = rec[f"{run}/in"][:n]
        inp = np.empty((n, len(INPUTS)), dtype=np.float32)
        inp[:, :5] = r[:, 1:6]
        inp[:, 5] = r[:, 6]
        inp[:, 6:8] = r[:, 7:9]
        inp[:, 8] = np.where(r[:, 9] != 0.0, r[:, 10], np.nan)
        inp[:, 9] = r[:, 11]
        for k, col in faults:
            if col == "all":
                inp[k, :5] = np.nan
            elif col == "dt":
                inp[k, 5] = 0.0
            else:
                inp[k, INPUTS.index(col)] = np.inf if col == "q" else np.nan
        reqs = [(int(k), int(kind)) for k, kind, _, _ in rec[f"{run}/requests"] if k < n]
        reqs = sorted(reqs + list(extra))
        eps = old.Eps("suboff70", DT, soe_path=root / tables[soe])
        out = np.empty((n, len(OUTPUTS)))
        lo_at_refresh = [0.0]
        x = inp.astype(np.float64)
        for k in range(n):
            now = k * DT
            for _ in [q for q in reqs if q[0] == k]:
                eps.override.request(_[1], now, True)
            z, zd, th, q, u, dt, so, do, gin, pin = x[k]
            eps.measure(now, z, zd, th, q, u, dt)
            a = eps.limit_speed(so, z, u, dt)
            b = eps.limit_depth(do, z, u, dt)
            c = eps.guard_pitch_order(gin, z) if not math.isnan(gin) else math.nan
            d = eps.limit_pitch(pin, th, u, dt)
            out[k] = [a, b, c, d, *_old_status(eps, z, lo_at_refresh)]
        data[f"{name}/inputs"] = inp
        data[f"{name}/requests"] = np.array(reqs, dtype=np.int64).reshape(-1, 2)
        data[f"{name}/soe"] = np.array(soe)
        data[f"{name}/sampled"] = out[::SAMPLE_EVERY]
        data[f"{name}/sha256"] = np.array(digest(out))
        print(name, n, "ticks", digest(out)[:16])
    np.savez_compressed(out_path, **data)


def record(out_path: str) -> None:
    """Fly the old firmware with the old EPS against the plant; keep every tick's EPS call
    arguments (now, z, ż, θ, q, U, dt, speed order, depth order, guard used, guard order, pitch
    command), results and status, and the override requests (tick, kind, t, authenticated)."""
    import harness  # the old tests/firmware/harness.py

    from subeps.firmware_py.eps import Eps
    from subeps.firmware_py.firmware import Firmware
    from subeps.sim.sensors import SensorModel
    from subeps.sim.trim import trim_level
    from subeps.sim.vehicle import load_vehicle

    class Recorder(Eps):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            self.rows, self.outs, self.stat, self.reqs = [], [], [], []

        def measure(self, now_s, z, zd, th, q, u, dt):
            self.cur = [now_s, z, zd, th, q, u, dt, math.nan, math.nan, 0.0, math.nan,
                        math.nan]
            self.out = [math.nan] * 4
            super().measure(now_s, z, zd, th, q, u, dt)

        def limit_speed(self, order, z, u, dt):
            self.cur[7] = order
            self.out[0] = super().limit_speed(order, z, u, dt)
            return self.out[0]

        def limit_depth(self, order, z, u, dt):
            self.cur[8] = order
            self.out[1] = super().limit_depth(order, z, u, dt)
            return self.out[1]

        def guard_pitch_order(self, order, z):
            self.cur[9], self.cur[10] = 1.0, order
            self.out[2] = super().guard_pitch_order(order, z)
            return self.out[2]

        def limit_pitch(self, cmd, th, u, dt):
            self.cur[11] = cmd
            self.out[3] = super().limit_pitch(cmd, th, u, dt)
            self.rows.append(self.cur)
            self.outs.append(self.out)
            self.stat.append(self.status.copy())
            return self.out[3]

    def req(kind, t):
        def ev(fw, u):
            fw.eps.reqs.append((len(fw.eps.rows), kind, t, 1.0))
            fw.request_override(kind, t, True)
        return ev

    def orders(**kw):
        return lambda fw, u: fw.set_orders(**kw)

    root = Path(harness.__file__).resolve().parents[2]
    real = root / "firmware_py/data/soe/suboff70.json"
    syn = root / "tests/firmware/data/soe_synthetic.json"
    runs = {   # kn, z0, duration, SOE table, events, sensor noise seed (None: true state)
        "deep_order_15kn": (15, 100.0, 400.0, real, [(5.0, orders(depth_m=290.0))], None),
        "speed_at_depth": (10, 270.0, 400.0, real,
                           [(5.0, orders(speed_kn=20.0, depth_m=270.0))], None),
        "pitch_order_guard": (15, 150.0, 200.0, syn, [(5.0, orders(pitch_deg=-12.0))], None),
        "pitch_limit": (10, 150.0, 60.0, syn, [(5.0, orders(pitch_deg=-30.0))], None),
        "override_depth": (15, 100.0, 320.0, syn,
                           [(4.0, orders(depth_m=400.0)), (5.0, req(1, 5.0)),
                            (7.0, req(1, 7.0)), (200.0, req(2, 200.0))], None),
        "override_pitch": (15, 100.0, 150.0, syn,
                           [(4.0, req(1, 4.0)), (6.0, req(1, 6.0)),
                            (7.0, orders(pitch_deg=-20.0))], None),
        "noisy_mixed": (12, 150.0, 400.0, real,
                        [(5.0, orders(depth_m=60.0)),
                         (100.0, orders(depth_m=285.0, speed_kn=16.0)),
                         (250.0, orders(speed_kn=6.0, depth_m=200.0))], 7),
    }
    v = load_vehicle("suboff70")
    data = {}
    for name, (kn, z0, dur, soe, evs, noise) in runs.items():
        t = trim_level(v, kn, z0)
        eps = Recorder("suboff70", DT, soe_path=soe)
        fw = Firmware("suboff70", 20, eps=eps)
        sens = SensorModel(v, seed=noise) if noise is not None else None
        harness.run(v, fw, t.x, t.u, dur, evs, sensors=sens)
        data[f"{name}/in"] = np.array(eps.rows)
        data[f"{name}/out"] = np.array(eps.outs)
        data[f"{name}/status"] = np.array(eps.stat)
        data[f"{name}/requests"] = np.array(eps.reqs, dtype=float).reshape(-1, 4)
    np.savez(out_path, **data)


if __name__ == "__main__":
    if sys.argv[1] == "record":
        record(sys.argv[2])
    else:
        golden(sys.argv[2], sys.argv[3])
