"""Weights files: a float or quantised network in versioned JSON with a SHA-256 checksum.

A file holds the network's arrays (name → dtype, shape, flat data), its kind (``float`` or
``quantised``), the SHA-256 of the arrays (:func:`weights_checksum`) and its provenance (the
command and seed that made it), so that a file can be reproduced and a changed or foreign file
is refused. Python, for the firmware's start-up and the tools; nothing here runs in the tick.

Arrays of a float network: ``V`` (n_in + 1, n_h), ``W`` (n_h + 1, 1), ``input_offset``,
``input_scale`` and ``params`` (b_v, b_w, Γ_W, Γ_V, κ, taylor 1/0, W_max, V_max); of a quantised
one: ``in_offset``, ``in_gain``, ``Vq``, ``bias1``, ``Wq`` (n_h, 1), ``bias2`` (1,), ``lut``,
``exponents`` (v, w) and, where stated, ``box_lo``, ``box_hi`` and ``bound`` (1,).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from subeps.firmware_py.network import Network
from subeps.firmware_py.quantised import QuantisedNetwork

WEIGHTS_FORMAT = "subeps-nn-weights"
WEIGHTS_VERSION = 1


class WeightsFileError(ValueError):
    """A weights file is malformed, of an unknown version, or fails its checksum."""


def _float_arrays(net: Network) -> dict[str, np.ndarray]:
    return {"V": net.V, "W": net.W, "input_offset": net.input_offset,
            "input_scale": net.input_scale, "params": net.params_vector}


def _quantised_arrays(q: QuantisedNetwork) -> dict[str, np.ndarray]:
    arrays = {"in_offset": q.in_offset, "in_gain": q.in_gain, "Vq": q.Vq, "bias1": q.bias1,
              "Wq": q.Wq, "bias2": q.bias2, "lut": q.lut,
              "exponents": np.array([q.v_exponent, q.w_exponent], dtype=np.int32)}
    for name in ("box_lo", "box_hi", "bound"):
        if getattr(q, name) is not None:
            arrays[name] = getattr(q, name)
    return arrays


def weights_checksum(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 over the arrays in name order: name, dtype, shape and little-endian C-order bytes."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_weights(path: str | Path, net: Network | QuantisedNetwork, *, command: str,
                 seed: int | None) -> str:
    """Write ``net`` to a versioned JSON weights file; return its SHA-256 checksum.

    ``command`` and ``seed`` record how the weights were made (e.g. the trainer's command line).
    """
    if isinstance(net, Network):
        kind, arrays = "float", _float_arrays(net)
    elif isinstance(net, QuantisedNetwork):
        kind, arrays = "quantised", _quantised_arrays(net)
    else:
        raise TypeError(f"save_weights: not a network: {type(net).__name__}")
    digest = weights_checksum(arrays)
    doc = {
        "format": WEIGHTS_FORMAT,
        "version": WEIGHTS_VERSION,
        "kind": kind,
        "provenance": {"command": command, "seed": seed},
        "sha256": digest,
        "arrays": {k: {"dtype": np.asarray(a).dtype.str, "shape": list(np.shape(a)),
                       "data": np.asarray(a).reshape(-1).tolist()} for k, a in arrays.items()},
    }
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")
    return digest


def load_weights(path: str | Path) -> Network | QuantisedNetwork:
    """Read a weights file written by :func:`save_weights`, verifying format and checksum.

    The provenance is attached to the returned network as ``provenance``. Every failure is a
    :class:`WeightsFileError` naming the file.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        if doc.get("format") != WEIGHTS_FORMAT:
            raise WeightsFileError(f"{path}: not a {WEIGHTS_FORMAT} file")
        if doc.get("version") != WEIGHTS_VERSION:
            raise WeightsFileError(f"{path}: weights file version {doc.get('version')!r}, "
                                   f"this firmware reads version {WEIGHTS_VERSION}")
        arrays = {k: np.array(v["data"], dtype=np.dtype(v["dtype"])).reshape(v["shape"])
                  for k, v in doc["arrays"].items()}
        kind = doc["kind"]
        stated = doc["sha256"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError) as exc:
        if isinstance(exc, WeightsFileError):
            raise
        raise WeightsFileError(f"{path}: cannot read weights file: {exc}") from exc
    digest = weights_checksum(arrays)
    if digest != stated:
        raise WeightsFileError(f"{path}: checksum mismatch (file says {stated}, "
                               f"weights give {digest})")
    try:
        if kind == "float":
            p = arrays["params"]
            V, W = arrays["V"], arrays["W"]
            net: Network | QuantisedNetwork = Network(
                V.shape[0] - 1, V.shape[1], W.shape[1], input_offset=arrays["input_offset"],
                input_scale=arrays["input_scale"], bias_v=p[0], bias_w=p[1], gamma_w=p[2],
                gamma_v=p[3], kappa=p[4], taylor_term=bool(p[5]), w_max=p[6], v_max=p[7],
                V=V, W=W)
        elif kind == "quantised":
            e = arrays["exponents"]
            net = QuantisedNetwork(arrays["in_offset"], arrays["in_gain"], arrays["Vq"],
                                   arrays["bias1"], int(e[0]), arrays["Wq"], arrays["bias2"],
                                   int(e[1]), arrays["lut"], arrays.get("box_lo"),
                                   arrays.get("box_hi"), arrays.get("bound"))
        else:
            raise WeightsFileError(f"{path}: unknown network kind {kind!r}")
    except (KeyError, IndexError, ValueError) as exc:
        if isinstance(exc, WeightsFileError):
            raise
        raise WeightsFileError(f"{path}: not a valid {kind} network: {exc}") from exc
    net.provenance = dict(doc.get("provenance", {}))
    return net
