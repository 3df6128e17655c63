"""The compiled EPS gives the pre-port EPS's outputs bit for bit on recorded inputs.

``data/eps_replay.npz`` holds six segments of 1000 ticks: the EPS inputs of closed-loop runs of
the old firmware against the plant (deep and shallow orders, speed at depth, a guarded pitch
order, the pitch limit, the override engaged and released, sensor noise with injected faults),
and what the old EPS made of them: the commands and the status, per tick (a SHA-256 of every
tick's outputs, and every 20th tick in full for diagnosis). How it was made, and the two ways in
which the old status is read (the ICD's bit order, ``iterations`` as the largest count):
``data/make_eps_replay.py``.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pytest
from eps_blocks import Eps

from subeps.firmware_py.eps_data import DATA_DIR
from subeps.firmware_py.signals import EPS_STATUS

HERE = Path(__file__).with_name("data")
GOLDEN = np.load(HERE / "eps_replay.npz")
SEGMENTS = sorted({k.split("/")[0] for k in GOLDEN.files})
TABLES = {"real": DATA_DIR / "soe" / "suboff70.json", "synthetic": HERE / "soe_synthetic.json"}
DT = 0.05
COMMANDS = ("speed_cmd", "depth_cmd", "guard_out", "pitch_out")
STATUS = ("active_limits", "speed_margin_mps", "depth_margin_m", "pitch_margin_rad",
          "trim_speed_mps", "trim_depth_m", "trim_pitch_rad", "speed_requested_mps",
          "depth_requested_m", "pitch_requested_rad", "speed_limited_mps", "depth_limited_m",
          "pitch_limited_rad", "converged", "iterations", "speed_hi_mps", "speed_lo_mps",
          "depth_hi_m", "depth_lo_m", "pitch_hi_rad", "pitch_lo_rad", "z_max_m", "z_min_m",
          "interventions")


def replay(segment: str) -> np.ndarray:
    inp = GOLDEN[f"{segment}/inputs"].astype(np.float64)
    reqs = [tuple(r) for r in GOLDEN[f"{segment}/requests"]]
    eps = Eps("suboff70", DT, soe_path=TABLES[str(GOLDEN[f"{segment}/soe"])])
    st = eps.status
    out = np.empty((len(inp), len(COMMANDS) + len(STATUS)))
    for k, (z, zd, th, q, u, dt, so, do, gin, pin) in enumerate(inp):
        now = k * DT
        for tk, kind in reqs:
            if tk == k:
                eps.override_request(int(kind), now, True)
        eps.measure(now, z, zd, th, q, u, dt)
        a = eps.limit_speed(so, z, u, dt)
        b = eps.limit_depth(do, z, u, dt)
        c = eps.guard_pitch_order(gin, z) if not math.isnan(gin) else math.nan
        d = eps.limit_pitch(pin, th, u, dt)
        out[k, :4] = a, b, c, d
        out[k, 4:] = [st[n] for n in STATUS]
    return out


def test_the_status_columns_are_the_icds_fields():
    assert set(STATUS) == set(EPS_STATUS.names)


@pytest.mark.parametrize("segment", SEGMENTS)
def test_outputs_are_the_old_eps_bit_for_bit(segment):
    out = replay(segment)
    sampled = GOLDEN[f"{segment}/sampled"]
    got = out[::20]
    same = (got == sampled) | (np.isnan(got) & np.isnan(sampled))
    if not same.all():
        k, c = np.argwhere(~same)[0]
        name = (COMMANDS + STATUS)[c]
        pytest.fail(f"{segment}: tick {20 * k} {name}: {got[k, c]!r} != {sampled[k, c]!r}")
    digest = hashlib.sha256(np.ascontiguousarray(out, dtype="<f8").tobytes()).hexdigest()
    assert digest == str(GOLDEN[f"{segment}/sha256"])
