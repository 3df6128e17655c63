"""Offline-trained EPS networks: they beat the linear model on held-out runs, the quantised form
stays within its stated bound of the float reference, and the weights files are reproducible
(files and tampering: test_weights.py).

The held-out runs here use seed 2001, which neither training (seed 1) nor the trainer's own
held-out report and hyper-parameter choice (seed 1001) has seen. Measured with the committed
files (8 runs × 420 s, autopilot with the speed-scheduled depth loop): RMS acceleration
prediction error of linear + quantised network over the linear model alone 0.963 (depth), 0.793
(pitch), 0.882 (speed); in the firmware's estimator (one-tick prediction, 3 runs) 0.850, 0.758,
0.972. The depth error is driven largely by states the network does not see (the depth-order
prefilter, the loop's integrator, the pitch loop), so the depth network helps least offline.
(Before 2026-12-13 the trainer flew its runs without telling the depth stage the speed, so its
data came from an autopilot other than the firmware's; the depth prior then gave 1.006 in the
estimator.)
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from eps_blocks import Estimator
from reference_network import float_outputs, quantised_outputs

from subeps.firmware_py import estimator, model_error
from subeps.firmware_py.eps import PARAMS, STATE
from subeps.firmware_py.eps_data import load_params
from subeps.firmware_py.network import Network
from subeps.firmware_py.quantised import QuantisedNetwork
from subeps.firmware_py.record import kernel
from subeps.firmware_py.weights import load_weights
from subeps.tools import train_nn

DATA = Path(train_nn.OUT_DIR)
SOE = Path(__file__).with_name("data") / "soe_synthetic.json"
HELD_OUT_SEED = 2001
HELD_OUT_RUNS = 8


def files(channel: str) -> tuple[Path, Path]:
    return DATA / f"nn_suboff70_{channel}.json", DATA / f"nn_suboff70_{channel}_float.json"


@pytest.fixture(scope="module")
def nets():
    return {c: tuple(load_weights(p) for p in files(c)) for c in train_nn.CHANNELS}


@pytest.fixture(scope="module")
def held_out():
    cfg = train_nn.TrainConfig()
    return train_nn.simulate("suboff70", HELD_OUT_SEED, HELD_OUT_RUNS, cfg)


def train_nn_limits() -> dict[str, float]:
    p = PARAMS.new()[0]
    load_params(p, "suboff70", soe_path=SOE)
    return {c: float(p[c]["model"]["prior_limit"]) for c in train_nn.CHANNELS}


def reference_prior(q, X: np.ndarray) -> np.ndarray:
    """Δ̂₀ = ν_q(x) − ν_q(trim x) from the independent NumPy implementation."""
    return quantised_outputs(q, X) - quantised_outputs(q, train_nn.trim_of(X))


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a ** 2)))


# ---------------------------------------------------------------- (a) the network helps


def test_network_beats_the_linear_model_on_held_out_runs(nets, held_out, record_property):
    ratios = {}
    for c in train_nn.CHANNELS:
        q, f = nets[c]
        d = held_out[c]
        linear = rms(d["delta"])                       # error of the linear model alone
        with_q = rms(d["delta"] - train_nn.prior_outputs(q, d["X"]))
        with_f = rms(d["delta"] - train_nn.prior_outputs(f, d["X"]))
        ratios[c] = (with_f / linear, with_q / linear)
        record_property(f"{c}_ratio_float", round(with_f / linear, 4))
        record_property(f"{c}_ratio_quantised", round(with_q / linear, 4))
    print("held-out error ratio (float, quantised):",
          {c: tuple(round(r, 3) for r in v) for c, v in ratios.items()})
    assert ratios["depth"][1] < 0.99                   # measured 0.973
    assert ratios["pitch"][1] < 0.88                   # measured 0.840
    assert ratios["speed"][1] < 0.85                   # measured 0.752


def estimator_errors(est: Estimator, d: dict, rd2: bool, runs: int) -> np.ndarray:
    """One-tick prediction errors of the firmware's estimator replaying held-out runs:
    rate (v̂ − ẏ next tick) for relative degree 2, ŷ − y next tick for relative degree 1."""
    out = []
    for r in np.unique(d["run"])[:runs]:
        X = d["X"][d["run"] == r]
        est.reset(X[0, 0], X[0, 1] if rd2 else 0.0)
        e = np.empty(len(X) - 1)
        for k in range(len(X) - 1):
            y_hat = est.update(X[k, 2], X[k, 0], X[k, 1] if rd2 else math.nan, X[k, 3], 0.05)
            e[k] = est.rate_hat - X[k + 1, 1] if rd2 else y_hat - X[k + 1, 0]
        out.append(e[100:])
    return np.concatenate(out)


def test_prior_reduces_the_firmware_estimators_prediction_error(held_out, record_property):
    """The same comparison inside the firmware: the EPS estimators (online learning off) with
    and without the quantised prior, replaying the first 3 held-out runs of each channel."""
    ratios = {}
    def channel(c: str, prior: bool) -> Estimator:
        p = PARAMS.new()[0]
        load_params(p, "suboff70", 0.05, soe_path=SOE, learn=False, prior=prior)
        pa, sa = estimator.PARAMS.new(), estimator.STATE.new()
        pa[0] = p[c]
        sa[0] = STATE.new()[0][c]
        return Estimator(pa, sa)

    for c in train_nn.CHANNELS:
        rd2 = c != "speed"
        a = rms(estimator_errors(channel(c, False), held_out[c], rd2, 3))
        b = rms(estimator_errors(channel(c, True), held_out[c], rd2, 3))
        ratios[c] = b / a
        record_property(f"{c}_estimator_ratio", round(b / a, 4))
    print("held-out estimator one-tick prediction error ratio:",
          {c: round(r, 3) for c, r in ratios.items()})
    assert ratios["depth"] < 0.95         # measured 0.850 (depth rate)
    assert ratios["pitch"] < 0.9          # measured 0.758 (pitch rate)
    assert ratios["speed"] < 0.98         # measured 0.972 (speed)


# ---------------------------------------------------------------- (b) quantised vs float


def test_quantised_and_float_agree_within_the_stated_bound(nets, held_out):
    for c in train_nn.CHANNELS:
        q, f = nets[c]
        assert isinstance(q, QuantisedNetwork) and isinstance(f, Network)
        X = held_out[c]["X"]
        inside = train_nn.in_box(X, q.box_lo, q.box_hi)
        assert inside.mean() > 0.98, f"{c}: held-out inputs left the training box"
        X = X[inside]
        diff = np.abs(quantised_outputs(q, X) - float_outputs(f, X))
        assert diff.max() <= q.bound[0], f"{c}: {diff.max():.3e} > bound {q.bound[0]:.3e}"
        # the prior is two evaluations (x and its trim point): within twice the bound
        prior = np.abs(reference_prior(q, X)
                       - (float_outputs(f, X) - float_outputs(f, train_nn.trim_of(X))))
        assert prior.max() <= 2.0 * q.bound[0]
        # the stated bound is small against the range the firmware lets the prior take
        limit = train_nn_limits()[c]
        assert 2.0 * q.bound[0] < 0.3 * limit


@kernel
def _prior_value(se, pe, x):
    return model_error.clip_delta(model_error.prior(se.model, pe.model, x),
                                  pe.model.prior_limit)


def test_firmware_prior_is_the_quantised_network_bit_exact(nets, held_out):
    """The EPS's Δ̂₀ is ν_q(x) − ν_q(y, 0, y, U), clipped, from the integer kernel: the same
    floats as the independent NumPy implementation of the quantised network."""
    p, s = PARAMS.new()[0], STATE.new()[0]
    load_params(p, "suboff70", 0.05, soe_path=SOE)
    for c in train_nn.CHANNELS:
        pe, se = p[c], s[c]
        assert pe["model"]["has_prior"]
        lim = float(pe["model"]["prior_limit"])
        X = held_out[c]["X"][::97]
        ref = np.clip(reference_prior(nets[c][0], X), -lim, lim)
        got = np.array([_prior_value(se, pe, np.ascontiguousarray(x)) for x in X])
        assert np.array_equal(got, ref)
        # at a trim point (ẏ = 0, y = u) the prior is exactly zero
        for x in X[:20]:
            assert _prior_value(se, pe, np.array([x[0], 0.0, x[0], x[3]])) == 0.0


# ---------------------------------------------------------------- (c) files and reproducibility


SMALL = train_nn.TrainConfig(runs=4, holdout_runs=0, duration_s=150.0, iterations=15)


def test_trainer_is_reproducible_from_its_seed(tmp_path):
    """Reduced configuration (the full run is the slow test below)."""
    sums = []
    for k in range(2):
        results, _, _ = train_nn.train("suboff70", 1, SMALL, holdout=False)
        sums.append(train_nn.write(results, "suboff70", 1, SMALL, tmp_path / str(k)))
    assert sums[0] == sums[1]
    assert len(sums[0]) == 6
    for name in sums[0]:
        a = (tmp_path / "0" / name).read_bytes()
        assert a == (tmp_path / "1" / name).read_bytes()
        doc = json.loads(a)
        assert doc["provenance"]["command"] == (
            "python -m subeps.tools.train_nn --vehicle suboff70 --seed 1 --runs 4 --holdout-runs 0 "
            "--duration-s 150 --iterations 15")
    other, _, _ = train_nn.train("suboff70", 2, SMALL, holdout=False)
    assert train_nn.write(other, "suboff70", 2, SMALL, tmp_path / "2") != sums[0]


@pytest.mark.slow
def test_full_training_reproduces_the_committed_files(tmp_path):
    cfg = train_nn.TrainConfig()
    results, _, _ = train_nn.train("suboff70", 1, cfg, holdout=False)
    sums = train_nn.write(results, "suboff70", 1, cfg, tmp_path)
    for name, digest in sums.items():
        assert json.loads((DATA / name).read_text())["sha256"] == digest, name
