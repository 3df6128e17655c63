"""Offline quantisation: a float :class:`~network.Network` → a :class:`~quantised.QuantisedNetwork`
with a stated worst-case bound on |ν_q − ν| over an input box (a tool-side step, in Python).

:func:`quantise` folds the network's own input normalisation and the box into layer 1, picks
the largest power-of-two scales whose int8 weights and int32 accumulators cannot overflow,
derives the bound from the weight and input quantisation steps, the table error and the
Lipschitz constant of tanh, and checks it on the box corners and random samples (a violation
raises: it would be a bug in the derivation or the kernel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from subeps.firmware_py.network import Network
from subeps.firmware_py.quantised import (
    INPUT_FRACTION_BITS,
    INT32_MAX,
    LUT_SIZE,
    LUT_STEP_BITS,
    SIGMA_FRACTION_BITS,
    Z_FRACTION_BITS,
    QuantisedNetwork,
)

TANH_CURVATURE = 4.0 / (3.0 * math.sqrt(3.0))
"""max |tanh″| (for the table's interpolation error)."""


@dataclass(frozen=True)
class Quantisation:
    """Result of :func:`quantise`: the network, the stated bound and its empirical check."""

    network: QuantisedNetwork
    bound: np.ndarray  # worst-case |ν_q − ν| over the box (1 element)
    empirical: np.ndarray  # largest |ν_q − ν| seen on the check samples (1 element)
    samples: int


def tanh_table() -> np.ndarray:
    """int16 Q0.15 table of tanh at z = −8 + k/64, k = 0..1024 (round half up, ±32767)."""
    step = math.ldexp(1.0, LUT_STEP_BITS - Z_FRACTION_BITS)
    z = -8.0 + step * np.arange(LUT_SIZE)
    t = np.floor(np.tanh(z) * 2.0**SIGMA_FRACTION_BITS + 0.5)
    return np.clip(t, -32767, 32767).astype(np.int16)


def power_of_two_exponent(max_abs: float, limit: int = 127) -> int:
    """Largest e with max_abs·2^e ≤ limit (scale 2^−e)."""
    if max_abs <= 0.0:
        return 0
    return math.floor(math.log2(limit / max_abs))


def _box(v, n: int, name: str) -> np.ndarray:
    a = np.array(v, dtype=np.float64).reshape(-1)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"quantise: {name} must be {n} finite numbers")
    return a


def _int8_layer(weights: np.ndarray, bias: np.ndarray, fraction_bits: int,
                input_max: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Weights as int8 at scale 2^e and the bias (integers, still float) at 2^(e + fraction_bits),
    for the largest e at which the worst accumulation, Σ|w|·``input_max`` + |b| per output,
    fits an int32."""
    e = power_of_two_exponent(float(np.abs(weights).max()))
    while True:
        wq = np.clip(np.floor(weights * 2.0**e + 0.5), -127, 127).astype(np.int8)
        b = np.floor(bias * 2.0**(e + fraction_bits) + 0.5)
        worst = np.abs(wq.astype(np.int64)).sum(axis=0) * input_max + np.abs(b)
        if np.all(worst <= INT32_MAX):
            return wq, b, e
        e -= 1


def quantise(net: Network, box_lo, box_hi, *, check_samples: int = 4096,
             seed: int = 0) -> Quantisation:
    """Quantise ``net`` for inputs in the box ``[box_lo, box_hi]`` and bound the error.

    Bound (all quantities known after quantisation; δ = realised rounding errors, each at most
    half a step):

    * layer 1 on the box-normalised input x̂ ∈ [−1, 1]ⁿ (rounding 2^−15 per input), folded
      weights V′ (int8, error δV′) and int32 bias β (error ≤ 2^−(e_V+15)), requantised to Q3.12
      (≤ 2^−13): ``ε_z,j = Σ_i|δV′_ij| + 2^−15·Σ_i|V′_ij| + 2^−(e_V+15) + 2^−13``;
    * tanh: ``ε_σ,j = L_j·ε_z,j + ε_table`` with L_j the largest sech² over the reachable z_j
      range widened by ε_z,j (1 if it contains 0), and ε_table = entry rounding 2^−15 +
      interpolation rounding 2^−16 + interpolation error h²/8·max|tanh″| (h = 1/64) + clamping
      at |z| = 8 (1 − tanh(8 − 2^−12));
    * layer 2 with |σ̂| ≤ 1: ``bound = Σ_j|δW_j| + Σ_j|W_j|·ε_σ,j + 2^−(e_W+16)`` plus 10⁻¹²
      for the float64 reference's own rounding.
    """
    lo = _box(box_lo, net.n_inputs, "box_lo")
    hi = _box(box_hi, net.n_inputs, "box_hi")
    if np.any(hi <= lo):
        raise ValueError("quantise: need box_lo < box_hi in every input")
    m = 0.5 * (lo + hi)
    h = 0.5 * (hi - lo)
    # contiguous copies: the matrix products then round as they did when the weights files
    # were made (a strided view may take another summation path)
    V = np.ascontiguousarray(net.V)
    W = np.ascontiguousarray(net.W)
    offset = np.ascontiguousarray(net.input_offset)
    scale = np.ascontiguousarray(net.input_scale)
    # fold the network's own normalisation and the box into layer 1: z = β + V′ᵀx̂
    Vf = V[1:] * (h / scale)[:, None]
    beta = net.bias_v * V[0] + ((m - offset) / scale) @ V[1:]
    # layer 1 accumulates int16 inputs (|x̂| ≤ 32768), layer 2 tanh outputs clamped to ±32767
    Vq, b1, e_v = _int8_layer(Vf, beta, INPUT_FRACTION_BITS, -int(np.iinfo(np.int16).min))
    Wf = W[1:]
    b2f = net.bias_w * W[0]
    Wq, b2, e_w = _int8_layer(Wf, b2f, SIGMA_FRACTION_BITS, int(np.iinfo(np.int16).max))
    gain = 2.0**INPUT_FRACTION_BITS / h
    q = QuantisedNetwork(m, gain, Vq, b1.astype(np.int32), e_v, Wq, b2.astype(np.int32), e_w,
                         tanh_table(), box_lo=lo, box_hi=hi)

    # ---- analytic bound
    dV = np.abs(Vq * 2.0**-e_v - Vf)
    eps_z = (dV.sum(axis=0) + 2.0**-(INPUT_FRACTION_BITS + 1) * np.abs(Vf).sum(axis=0)
             + 2.0**-(e_v + INPUT_FRACTION_BITS + 1)
             + (2.0**-(Z_FRACTION_BITS + 1) if q.shift1 > 0 else 0.0))
    reach = np.abs(Vf).sum(axis=0) + eps_z
    z_near = np.where(np.abs(beta) > reach, np.abs(beta) - reach, 0.0)
    lipschitz = 1.0 / np.cosh(z_near) ** 2
    lut_h = math.ldexp(1.0, LUT_STEP_BITS - Z_FRACTION_BITS)
    eps_table = (2.0**-SIGMA_FRACTION_BITS + 2.0**-(SIGMA_FRACTION_BITS + 1)
                 + lut_h**2 / 8.0 * TANH_CURVATURE
                 + (1.0 - math.tanh(8.0 - 2.0**-Z_FRACTION_BITS)))
    eps_sigma = np.minimum(lipschitz * eps_z, 2.0) + eps_table
    dW = np.abs(Wq * 2.0**-e_w - Wf)
    bound = (dW.sum(axis=0) + np.abs(Wf).T @ eps_sigma
             + 2.0**-(e_w + SIGMA_FRACTION_BITS + 1) + 1e-12)
    q.bound = bound

    # ---- empirical check on corners and random points of the box
    rng = np.random.default_rng(seed)
    n = net.n_inputs
    corners = np.array([[(k >> i) & 1 for i in range(n)] for k in range(2**min(n, 10))], float)
    X = np.vstack([lo + corners * (hi - lo), rng.uniform(lo, hi, (check_samples, n))])
    err = np.array([np.abs(q.outputs(X) - net.outputs(X)).max()])
    if np.any(err > bound):
        raise AssertionError(f"quantise: empirical error {err} exceeds the stated bound {bound}")
    return Quantisation(q, bound, err, len(X))
