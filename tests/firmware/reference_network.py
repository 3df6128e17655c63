"""Independent NumPy implementations of the float and the quantised network (for checks).

Written apart from the kernels (batch matrix products in float64; the quantised form in NumPy
int64 with explicit shifts), so that a test comparing them with ``network.forward`` /
``quantised.evaluate`` checks the kernels rather than restating them.
"""

from __future__ import annotations

import numpy as np

from subeps.firmware_py.quantised import LUT_SIZE, LUT_STEP_BITS


def float_outputs(net, X: np.ndarray) -> np.ndarray:
    """ν(X) of a :class:`~network.Network` for rows of X (float64 matrix products)."""
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    xn = (X - net.input_offset) / net.input_scale
    z = net.bias_v * net.V[0] + xn @ net.V[1:]
    return (net.bias_w * net.W[0] + np.tanh(z) @ net.W[1:])[:, 0]


def quantised_outputs(q, X: np.ndarray) -> np.ndarray:
    """ν_q(X) of a :class:`~quantised.QuantisedNetwork` in NumPy int64."""
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    v = np.nan_to_num((X - q.in_offset) * q.in_gain, nan=0.0)
    xq = np.clip(np.floor(np.clip(v, -32768.0, 32767.0) + 0.5), -32768, 32767).astype(np.int64)
    acc1 = xq @ q.Vq.astype(np.int64) + q.bias1.astype(np.int64)
    half = (1 << (q.shift1 - 1)) if q.shift1 > 0 else 0
    zq = np.clip((acc1 + half) >> q.shift1, -32768, 32767)
    u = zq + 32768
    idx = u >> LUT_STEP_BITS
    frac = u & ((1 << LUT_STEP_BITS) - 1)
    lut = q.lut.astype(np.int64)
    t0 = lut[idx]
    sq = t0 + (((lut[np.minimum(idx + 1, LUT_SIZE - 1)] - t0) * frac
                + (1 << (LUT_STEP_BITS - 1))) >> LUT_STEP_BITS)
    acc2 = sq @ q.Wq.astype(np.int64) + q.bias2.astype(np.int64)
    return (acc2 * q.out_scale)[:, 0]
