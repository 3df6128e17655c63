"""Weights files: round trips of both kinds, checksum, version and format checks."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from reference_network import quantised_outputs

from subeps.firmware_py.eps import CHANNELS
from subeps.firmware_py.network import Network
from subeps.firmware_py.quantised import QuantisedNetwork
from subeps.firmware_py.quantiser import quantise
from subeps.firmware_py.weights import (
    WeightsFileError,
    load_weights,
    save_weights,
    weights_checksum,
)

LO = np.array([-math.pi, -1.0])
HI = np.array([math.pi, 1.0])


@pytest.fixture(scope="module")
def trained():
    net = Network(2, 10, input_scale=[math.pi, 1.0], gamma_w=5.0, gamma_v=10.0, kappa=0.001,
                  init_scale=2.0, seed=5, taylor_term=False)
    rng = np.random.default_rng(105)
    for x in rng.uniform(LO, HI, (5000, 2)):
        nu = net.forward(x)
        net.update(nu - 0.3 * math.sin(x[0]) * x[1], 0.01)
    return net, quantise(net, LO, HI, check_samples=2000)


def test_float_weights_round_trip(tmp_path, trained):
    net, _ = trained
    path = tmp_path / "pitch.json"
    digest = save_weights(path, net, command="subeps train --channel pitch", seed=7)
    back = load_weights(path)
    assert isinstance(back, Network)
    assert np.array_equal(back.V, net.V) and np.array_equal(back.W, net.W)
    assert back.kappa == net.kappa and back.taylor_term == net.taylor_term
    assert back.provenance == {"command": "subeps train --channel pitch", "seed": 7}
    x = np.array([0.4, -0.3])
    assert back.predict(x) == net.predict(x)
    assert json.loads(path.read_text())["sha256"] == digest


def test_quantised_weights_round_trip(tmp_path, trained):
    _, qz = trained
    path = tmp_path / "pitch_q.json"
    save_weights(path, qz.network, command="subeps quantise pitch.json", seed=None)
    back = load_weights(path)
    assert isinstance(back, QuantisedNetwork)
    assert np.array_equal(back.Vq, qz.network.Vq) and np.array_equal(back.lut, qz.network.lut)
    assert np.array_equal(back.bound, qz.bound)
    assert np.array_equal(back.box_lo, LO) and np.array_equal(back.box_hi, HI)
    X = np.random.default_rng(3).uniform(LO, HI, (200, 2))
    assert np.array_equal(quantised_outputs(back, X), quantised_outputs(qz.network, X))
    assert np.array_equal(back.outputs(X), qz.network.outputs(X))


def test_tampered_or_foreign_weights_are_refused(tmp_path, trained):
    net, _ = trained
    path = tmp_path / "w.json"
    save_weights(path, net, command="test", seed=1)
    doc = json.loads(path.read_text())
    doc["arrays"]["W"]["data"][3] += 1e-9
    path.write_text(json.dumps(doc))
    with pytest.raises(WeightsFileError, match="checksum"):
        load_weights(path)
    doc["version"] = 99
    path.write_text(json.dumps(doc))
    with pytest.raises(WeightsFileError, match="version"):
        load_weights(path)
    doc["version"], doc["format"] = 1, "something-else"
    path.write_text(json.dumps(doc))
    with pytest.raises(WeightsFileError, match="not a subeps-nn-weights"):
        load_weights(path)
    path.write_text("{not json")
    with pytest.raises(WeightsFileError, match=str(path.name)):
        load_weights(path)
    with pytest.raises(WeightsFileError, match="cannot read"):
        load_weights(tmp_path / "missing.json")


# ---------------------------------------------------------------- the committed files
DATA = Path(__file__).resolve().parents[2] / "firmware_py" / "data"


def files(channel: str) -> tuple[Path, Path]:
    return DATA / f"nn_suboff70_{channel}.json", DATA / f"nn_suboff70_{channel}_float.json"


def test_the_committed_files_load_with_checksum_and_provenance():
    for c in CHANNELS:
        q_path, f_path = files(c)
        for p in (q_path, f_path):
            doc = json.loads(p.read_text())
            net = load_weights(p)                       # verifies the checksum
            assert doc["sha256"] == weights_checksum(
                {k: np.array(v["data"], dtype=np.dtype(v["dtype"])).reshape(v["shape"])
                 for k, v in doc["arrays"].items()})
            assert net.provenance == {
                "command": "python -m subeps.tools.train_nn --vehicle suboff70 --seed 1",
                "seed": 1}
        q, f = load_weights(q_path), load_weights(f_path)
        assert isinstance(q, QuantisedNetwork) and isinstance(f, Network)
        assert q.Vq.dtype == np.int8 and q.Wq.dtype == np.int8
        assert q.acc1.dtype == np.int32 and q.acc2.dtype == np.int32
        assert q.bound is not None and q.box_lo is not None and q.n_inputs == 4


def test_the_committed_files_are_written_back_byte_for_byte(tmp_path):
    """Reading and writing again changes nothing (the format and the checksum are stable)."""
    for c in CHANNELS:
        for p in files(c):
            net = load_weights(p)
            out = tmp_path / p.name
            save_weights(out, net, command=net.provenance["command"],
                         seed=net.provenance["seed"])
            assert out.read_bytes() == p.read_bytes()


@pytest.mark.parametrize("channel", CHANNELS)
def test_a_tampered_committed_file_is_rejected(tmp_path, channel):
    src = files(channel)[0]
    doc = json.loads(src.read_text())
    w = doc["arrays"]["Vq"]["data"]
    w[0] = w[0] + 1 if w[0] < 127 else w[0] - 1       # one int8 weight, one step
    bad = tmp_path / src.name
    bad.write_text(json.dumps(doc))
    with pytest.raises(WeightsFileError, match="checksum"):
        load_weights(bad)
