"""Single-hidden-layer network for the EPS modelling error Δ̂: ``ν = Wᵀσ̄(Vᵀx̄)``.

``x̄ = [b_v, x_n]`` is the normalised input ``x_n = (x − offset)/scale`` with a bias entry,
``σ̄ = [b_w, tanh(z)]`` the hidden layer (bounded activations) with a bias entry, ``z = Vᵀx̄``.

Two forms:

* :class:`OnlineNetwork`, the float64 reference, with the online update law (Calise / Yavrucuk,
  e-modification, ξ the estimation error, implicit in the leakage term so it is stable for any
  step):

      Ẇ = −Γ_W[(σ̄ − σ̄′Vᵀx̄)ξᵀ + κ‖ξ‖W],   V̇ = −Γ_V[x̄ξᵀWᵀσ̄′ + κ‖ξ‖V],

  and a norm clip ‖W‖_F ≤ W_max, ‖V‖_F ≤ V_max (a projection onto a ball) that bounds the
  weights whatever ξ does.
* :class:`QuantisedNetwork`, the firmware's inference form: inputs quantised to int16 (Q1.14 on
  the normalised box), int8 weights with per-layer power-of-two scales, int32 biases and int32
  accumulators (ranges proven at quantisation), round-half-up arithmetic shifts, an int16 → int16
  tanh table with linear interpolation, and one exact power-of-two dequantisation at the output.
  It is integer-only, so it is bit-exact and deterministic; :func:`quantised_outputs` is an
  independent NumPy implementation to check that.

:func:`quantise` turns a float network and an input box into a quantised one together with a
worst-case bound on |ν_q − ν| over the box, derived from the weight and input quantisation
steps, the table error and the Lipschitz constant of tanh, and checked on samples.
:func:`save_weights` / :func:`load_weights` keep either form in a versioned JSON file with a
SHA-256 checksum of the arrays and the command and seed that made it.

Per-tick methods (``forward``, ``predict``, ``update``, ``step``) call one compiled kernel over
buffers that ``__init__`` allocates (and compiles, with a warm-up call): nothing is allocated
in the kernel, and the only allocation of a call is numba's boxing of each array argument
(freed on return), which is why each network hands its kernel one buffer per dtype.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numba as nb
import numpy as np

WEIGHTS_FORMAT = "subeps-nn-weights"
WEIGHTS_VERSION = 1

# Fixed-point formats of the quantised form.
INPUT_FRACTION_BITS = 14  # x_n ∈ [−1, 1] over the box → Q1.14 in int16 (±2 box before clamping)
Z_FRACTION_BITS = 12  # pre-activation z in int16, Q3.12: [−8, 8)
SIGMA_FRACTION_BITS = 15  # tanh output in int16, Q0.15, clamped to ±32767
LUT_STEP_BITS = 6  # table spacing 2^(6−12) = 1/64 in z; 1025 entries over [−8, 8]
LUT_SIZE = (1 << (16 - LUT_STEP_BITS)) + 1
_TANH_CURVATURE = 4.0 / (3.0 * math.sqrt(3.0))  # max |tanh″|
_INT32_MAX = 2**31 - 1


class WeightsFileError(ValueError):
    """A weights file is malformed, of an unknown version, or fails its checksum."""


# --------------------------------------------------------------------------- compiled kernels


@nb.njit(cache=True, nogil=True)
def _forward_math(x, offset, inv_scale, bias_v, bias_w, V, W, xbar, z, sigma, out):
    n_in = x.shape[0]
    n_h = V.shape[1]
    xbar[0] = bias_v
    for i in range(n_in):
        xbar[i + 1] = (x[i] - offset[i]) * inv_scale[i]
    sigma[0] = bias_w
    for j in range(n_h):
        acc = 0.0
        for i in range(n_in + 1):
            acc += V[i, j] * xbar[i]
        z[j] = acc
        sigma[j + 1] = math.tanh(acc)
    for o in range(W.shape[1]):
        acc = 0.0
        for k in range(n_h + 1):
            acc += W[k, o] * sigma[k]
        out[o] = acc
    return out[0]


@nb.njit(cache=True, nogil=True)
def _update_math(xbar, z, sigma, V, W, xi, g, gamma_w, gamma_v, kappa, taylor, dt, w_max,
                 v_max):
    n_x = V.shape[0]
    n_h = V.shape[1]
    n_out = W.shape[1]
    xi_norm = 0.0
    for o in range(n_out):
        xi_norm += xi[o] * xi[o]
    xi_norm = math.sqrt(xi_norm)
    cached = 0.0
    for i in range(n_x):
        cached += xbar[i]
    if not (xi_norm < math.inf and abs(cached) < math.inf):  # NaN/inf error or input: no step
        return
    # g_j = σ′(z_j)·Σ_o W[j+1, o]·ξ_o, from the weights before this step (row j of ξᵀWᵀσ̄′)
    for j in range(n_h):
        acc = 0.0
        for o in range(n_out):
            acc += W[j + 1, o] * xi[o]
        g[j] = (1.0 - sigma[j + 1] * sigma[j + 1]) * acc
    # W ← (W − dt·Γ_W·(σ̄ − σ̄′z)ξᵀ) / (1 + dt·Γ_W·κ‖ξ‖)
    hw = dt * gamma_w
    leak = 1.0 / (1.0 + hw * kappa * xi_norm)
    for k in range(n_h + 1):
        if k == 0:
            r = sigma[0]
        else:
            r = sigma[k] - taylor * (1.0 - sigma[k] * sigma[k]) * z[k - 1]
        for o in range(n_out):
            W[k, o] = (W[k, o] - hw * r * xi[o]) * leak
    hv = dt * gamma_v
    leak = 1.0 / (1.0 + hv * kappa * xi_norm)
    for i in range(n_x):
        for j in range(n_h):
            V[i, j] = (V[i, j] - hv * xbar[i] * g[j]) * leak
    # projection onto the balls ‖W‖_F ≤ w_max, ‖V‖_F ≤ v_max
    nw = 0.0
    for k in range(n_h + 1):
        for o in range(n_out):
            nw += W[k, o] * W[k, o]
    nw = math.sqrt(nw)
    if nw > w_max:
        f = w_max / nw
        for k in range(n_h + 1):
            for o in range(n_out):
                W[k, o] *= f
    nv = 0.0
    for i in range(n_x):
        for j in range(n_h):
            nv += V[i, j] * V[i, j]
    nv = math.sqrt(nv)
    if nv > v_max:
        f = v_max / nv
        for i in range(n_x):
            for j in range(n_h):
                V[i, j] *= f


# Each network keeps its whole state in one buffer per dtype; the entry kernels below take the
# buffers and cut the views, because numba's call overhead grows with every array argument
# (about 0.1 µs each) and the dynamic-trim solver calls a network several times per tick.
N_PARAMS = 8  # bias_v, bias_w, Γ_W, Γ_V, κ, taylor (1/0), W_max, V_max


def _network_size(n_in: int, n_h: int, n_out: int) -> int:
    cache = (n_in + 1) + n_h + (n_h + 1) + n_out
    return (N_PARAMS + 2 * n_in + (n_in + 1) * n_h + (n_h + 1) * n_out + 2 * cache + n_out
            + n_h)


@nb.njit(cache=True, nogil=True)
def _network_layout(p, n_in, n_h, n_out):
    """Views of a float network's buffer (the order ``_network_size`` counts)."""
    i = 0
    params = p[i:i + N_PARAMS]
    i += N_PARAMS
    offset = p[i:i + n_in]
    i += n_in
    inv_scale = p[i:i + n_in]
    i += n_in
    V = p[i:i + (n_in + 1) * n_h].reshape((n_in + 1, n_h))
    i += (n_in + 1) * n_h
    W = p[i:i + (n_h + 1) * n_out].reshape((n_h + 1, n_out))
    i += (n_h + 1) * n_out
    xbar = p[i:i + n_in + 1]
    i += n_in + 1
    z = p[i:i + n_h]
    i += n_h
    sigma = p[i:i + n_h + 1]
    i += n_h + 1
    out = p[i:i + n_out]
    i += n_out
    p_xbar = p[i:i + n_in + 1]
    i += n_in + 1
    p_z = p[i:i + n_h]
    i += n_h
    p_sigma = p[i:i + n_h + 1]
    i += n_h + 1
    prediction = p[i:i + n_out]
    i += n_out
    error = p[i:i + n_out]
    i += n_out
    g = p[i:i + n_h]
    i += n_h
    return (params, offset, inv_scale, V, W, xbar, z, sigma, out, p_xbar, p_z, p_sigma,
            prediction, error, g, i)


@nb.njit(cache=True, nogil=True)
def _network_forward(x, p, n_in, n_h, n_out, scratch):
    if x.shape[0] != n_in:  # wrong input length: no output rather than a stray read
        return math.nan
    (prm, off, inv, V, W, xbar, z, sigma, out, p_xbar, p_z, p_sigma, pred, _, _,
     _) = _network_layout(p, n_in, n_h, n_out)
    if scratch:
        return _forward_math(x, off, inv, prm[0], prm[1], V, W, p_xbar, p_z, p_sigma, pred)
    return _forward_math(x, off, inv, prm[0], prm[1], V, W, xbar, z, sigma, out)


@nb.njit(cache=True, nogil=True)
def _network_update(p, n_in, n_h, n_out, dt):
    (prm, _, _, V, W, xbar, z, sigma, _, _, _, _, _, error, g,
     _) = _network_layout(p, n_in, n_h, n_out)
    _update_math(xbar, z, sigma, V, W, error, g, prm[2], prm[3], prm[4], prm[5], dt, prm[6],
                 prm[7])


@nb.njit(cache=True, nogil=True)
def _network_step(x, p, n_in, n_h, n_out, dt):
    if x.shape[0] != n_in:
        return math.nan
    _network_update(p, n_in, n_h, n_out, dt)
    return _network_forward(x, p, n_in, n_h, n_out, False)


@nb.njit(cache=True, nogil=True)
def _quantised_math(x, offset, gain, Vq, bias1, shift1, lut, Wq, bias2, out_scale,
                    xq, acc1, zq, sq, acc2, out):
    n_in = x.shape[0]
    n_h = Vq.shape[1]
    # inputs → int16 Q1.14 on the normalised box, round half up, saturate; NaN → 0
    for i in range(n_in):
        v = (x[i] - offset[i]) * gain[i]
        if not v == v:
            v = 0.0
        if v > 32767.0:
            v = 32767.0
        elif v < -32768.0:
            v = -32768.0
        xq[i] = np.int16(math.floor(v + 0.5))
    half1 = np.int32(1 << (shift1 - 1)) if shift1 > 0 else np.int32(0)
    for j in range(n_h):
        acc = bias1[j]
        for i in range(n_in):
            acc = np.int32(acc + np.int32(Vq[i, j]) * np.int32(xq[i]))
        acc1[j] = acc
        # requantise to Q3.12, round half up, saturate to int16
        t = (np.int64(acc) + half1) >> shift1
        if t > 32767:
            t = 32767
        elif t < -32768:
            t = -32768
        zq[j] = np.int16(t)
        # tanh table: top bits index, low bits interpolate, round half up
        u = np.int32(t) + np.int32(32768)
        idx = u >> LUT_STEP_BITS
        frac = u & ((1 << LUT_STEP_BITS) - 1)
        t0 = np.int32(lut[idx])
        t1 = np.int32(lut[idx + 1])
        sq[j] = np.int16(t0 + (((t1 - t0) * frac + (1 << (LUT_STEP_BITS - 1)))
                               >> LUT_STEP_BITS))
    for o in range(Wq.shape[1]):
        acc = bias2[o]
        for j in range(n_h):
            acc = np.int32(acc + np.int32(Wq[j, o]) * np.int32(sq[j]))
        acc2[o] = acc
        out[o] = acc * out_scale
    return out[0]


def _quantised_sizes(n_in: int, n_h: int, n_out: int) -> tuple[int, int, int, int]:
    """Lengths of the float64, int8, int32 and int16 buffers of a quantised network."""
    return (2 * n_in + n_out, n_in * n_h + n_h * n_out, 2 * (n_h + n_out),
            LUT_SIZE + n_in + 2 * n_h)


@nb.njit(cache=True, nogil=True)
def _quantised_layout(f64, i8, i32, i16, n_in, n_h, n_out):
    """Views of a quantised network's buffers (the order ``_quantised_sizes`` counts)."""
    offset = f64[0:n_in]
    gain = f64[n_in:2 * n_in]
    output = f64[2 * n_in:2 * n_in + n_out]
    Vq = i8[0:n_in * n_h].reshape((n_in, n_h))
    Wq = i8[n_in * n_h:n_in * n_h + n_h * n_out].reshape((n_h, n_out))
    bias1 = i32[0:n_h]
    bias2 = i32[n_h:n_h + n_out]
    acc1 = i32[n_h + n_out:2 * n_h + n_out]
    acc2 = i32[2 * n_h + n_out:2 * (n_h + n_out)]
    lut = i16[0:LUT_SIZE]
    xq = i16[LUT_SIZE:LUT_SIZE + n_in]
    zq = i16[LUT_SIZE + n_in:LUT_SIZE + n_in + n_h]
    sq = i16[LUT_SIZE + n_in + n_h:LUT_SIZE + n_in + 2 * n_h]
    return offset, gain, output, Vq, Wq, bias1, bias2, acc1, acc2, lut, xq, zq, sq


@nb.njit(cache=True, nogil=True)
def _quantised_predict(x, f64, i8, i32, i16, n_in, n_h, n_out, shift1, out_scale):
    if x.shape[0] != n_in:  # wrong input length: no output rather than a stray read
        return math.nan
    (offset, gain, output, Vq, Wq, bias1, bias2, acc1, acc2, lut, xq, zq,
     sq) = _quantised_layout(f64, i8, i32, i16, n_in, n_h, n_out)
    return _quantised_math(x, offset, gain, Vq, bias1, shift1, lut, Wq, bias2, out_scale, xq,
                           acc1, zq, sq, acc2, output)


# --------------------------------------------------------------------------- compiled Δ̂ and solve
# One compiled call per Δ̂ evaluation (prior pair + online part) and one per dynamic-trim solve:
# the Python per-call overhead (attribute lookups, several small numba calls per evaluation) was
# most of the tick. The arithmetic is the Python path's, operation for operation (no fastmath),
# so the results are bit-identical; tests/firmware/test_eps.py checks that against the
# pure-Python DynamicTrimSolver.

# lims (float64): the prior's and the online part's clip limits (the network's); cfg (float64,
# one per solver): the estimator's limit on the sum, then the solver's constants
_C_DELTA_LIM = 0
_C_UMIN, _C_UMAX, _C_TOL, _C_MAXIT, _C_MINREL, _C_PATIENCE, _C_MINDU = 1, 2, 3, 4, 5, 6, 7
_N_CFG = 8
# res layout (float64): u_lim, converged, status, iterations, residual, slope, relaxation,
# failures added
_N_RES = 8


@nb.njit(cache=True, nogil=True)
def _clip_nb(d, lim):
    if not math.isfinite(d):
        return 0.0
    return d if -lim <= d <= lim else (lim if d > 0.0 else -lim)


@nb.njit(cache=True, nogil=True)
def _prior_pair(x, x0, qf, q8, q32, q16, q_dims, shift1, out_scale):
    """ν_q(x) − ν_q(x₀) with x₀ = (y, 0, y, U): the trim-referenced prior (unclipped)."""
    x0[0] = x[0]
    x0[1] = 0.0
    x0[2] = x[0]
    x0[3] = x[3]
    t = _quantised_predict(x0, qf, q8, q32, q16, q_dims[0], q_dims[1], q_dims[2], shift1,
                           out_scale)
    return _quantised_predict(x, qf, q8, q32, q16, q_dims[0], q_dims[1], q_dims[2], shift1,
                              out_scale) - t


@nb.njit(cache=True, nogil=True)
def _model_error(x, x0, qf, q8, q32, q16, q_dims, shift1, out_scale, has_prior, ob, o_dims,
                 has_online, lims, parts, mode, xi, dt):
    """Δ̂ = clip(Δ̂₀(x), lims[0]) + clip(Δ̂₁(x), lims[1]) in one call; ``mode`` 0: forward,
    1: predict (scratch activations), 2: step (one update with ξ over dt, then forward).
    Forward and step put the two parts in ``parts``."""
    d1 = 0.0
    if has_online:
        if mode == 2:
            (_, _, _, _, _, _, _, _, _, _, _, _, _, error, _,
             _) = _network_layout(ob, o_dims[0], o_dims[1], o_dims[2])
            # a non-finite error makes the kernel skip the update step (as OnlineNetwork.step)
            error[0] = xi if dt > 0.0 and math.isfinite(dt) else math.nan
            d1 = _network_step(x, ob, o_dims[0], o_dims[1], o_dims[2], dt)
        else:
            d1 = _network_forward(x, ob, o_dims[0], o_dims[1], o_dims[2], mode == 1)
    d1 = _clip_nb(d1, lims[1])
    d0 = 0.0
    if has_prior:
        d0 = _clip_nb(_prior_pair(x, x0, qf, q8, q32, q16, q_dims, shift1, out_scale), lims[0])
    if mode != 1:
        parts[0] = d0
        parts[1] = d1
    return d0 + d1


@nb.njit(cache=True, nogil=True)
def _delta_trim(x, x0, qf, q8, q32, q16, q_dims, shift1, out_scale, has_prior, ob, o_dims,
                has_online, lims, cfg):
    """The estimator's Δ̂ at x: clip(clip(Δ̂₀) + clip(Δ̂₁)) (predict: no learning state)."""
    d0 = 0.0
    if has_prior:
        d0 = _clip_nb(_prior_pair(x, x0, qf, q8, q32, q16, q_dims, shift1, out_scale),
                      lims[0])
    d1 = 0.0
    if has_online:
        d1 = _network_forward(x, ob, o_dims[0], o_dims[1], o_dims[2], True)
    return _clip_nb(d0 + _clip_nb(d1, lims[1]), cfg[_C_DELTA_LIM])


@nb.njit(cache=True, nogil=True)
def _solve_trim(x, x0, qf, q8, q32, q16, q_dims, shift1, out_scale, has_prior, ob, o_dims,
                has_online, lims, cfg, res, y_lim, a0, b0, c0, speed, u_start, u_safe):
    """``DynamicTrimSolver.solve`` with Δ̂ = ``_delta_trim`` at (y_lim, 0, u, U), compiled."""
    umin = cfg[_C_UMIN]
    umax = cfg[_C_UMAX]
    tol = cfg[_C_TOL]
    max_it = int(cfg[_C_MAXIT])
    min_rel = cfg[_C_MINREL]
    patience = int(cfg[_C_PATIENCE])
    min_du = cfg[_C_MINDU]
    res[3] = 0.0
    res[6] = 1.0
    res[5] = 0.0
    res[7] = 0.0
    status = -1
    if not math.isfinite(y_lim + a0 + b0 + c0 + u_start):
        status = 4                                   # NON_FINITE
    elif abs(b0) < 1e-12:
        status = 5                                   # NO_AUTHORITY
    else:
        base = a0 * y_lim + c0
        u = u_start if u_start < umax else umax
        u = u if u > umin else umin
        omega = 1.0
        prev_u = u
        prev_g = 0.0
        prev_du = math.inf
        growing = 0
        k = 0
        x[0] = y_lim
        x[1] = 0.0
        x[3] = speed
        while k < max_it:
            k += 1
            res[3] = k
            x[2] = u
            d = _delta_trim(x, x0, qf, q8, q32, q16, q_dims, shift1, out_scale, has_prior, ob,
                            o_dims, has_online, lims, cfg)
            g = -(base + d) / b0
            if not math.isfinite(g):
                status = 4
                break
            if k > 1 and abs(u - prev_u) > min_du:
                s = (g - prev_g) / (u - prev_u)
                res[5] = s
                if abs(s) < 1.0:
                    omega = 1.0
                elif s < 1.0:
                    omega = 1.0 / (1.0 - s)
                    omega = omega if omega > min_rel else min_rel
                else:
                    status = 3                       # DIVERGED
                    break
                res[6] = omega
            raw = u + omega * (g - u)
            un = raw if raw < umax else umax
            un = un if un > umin else umin
            du = abs(un - u)
            if du <= tol:
                res[0] = u
                res[4] = b0 * (u - g)
                res[1] = 1.0
                res[2] = 0.0 if un == raw else 1.0   # CONVERGED / SATURATED
                return u
            if du > prev_du:
                growing += 1
                if growing >= patience:
                    status = 3
                    break
            else:
                growing = 0
            prev_du = du
            prev_u = u
            prev_g = g
            u = un
        if status < 0:
            status = 2                               # MAX_ITERATIONS
    # fallback
    u = u_safe if math.isfinite(u_safe) else 0.5 * (umin + umax)
    u = u if u < umax else umax
    u = u if u > umin else umin
    res[0] = u
    res[1] = 0.0
    res[2] = status
    res[4] = math.nan
    res[7] = 1.0
    return u


# --------------------------------------------------------------------------- float reference


class _Param:
    """A scalar of the update law kept in the network's buffer, so the kernels see changes."""

    def __init__(self, index: int):
        self.index = index

    def __get__(self, net: OnlineNetwork, owner: type) -> float:
        return float(net.params[self.index])

    def __set__(self, net: OnlineNetwork, value: float) -> None:
        net.params[self.index] = value


class OnlineNetwork:
    """Float64 network with the e-modification update law (the learning form).

    ``forward(x)`` evaluates at x and keeps the activations for the next ``update``;
    ``predict(x)`` evaluates into separate scratch and leaves them alone (for the dynamic-trim
    solver, which probes other points); ``update(xi, dt)`` applies one step of the law with the
    estimation error ξ (= network output − target, a float or an array of ``n_outputs``) at the
    point of the last ``forward``; ``step(x, xi, dt)`` is ``update`` then ``forward`` in one call.

    ``taylor_term=False`` drops the −σ̄′Vᵀx̄ term from Ẇ, giving the plain gradient law (still
    with e-modification and the norm clip): it learns a static map faster, the full law is the
    one with the Lyapunov argument in the literature. All state (weights, the law's constants
    and the activations) lives in one float64 buffer; ``V``, ``W`` etc. are views of it.
    """

    bias_v = _Param(0)
    bias_w = _Param(1)
    gamma_w = _Param(2)
    gamma_v = _Param(3)
    kappa = _Param(4)
    w_max = _Param(6)
    v_max = _Param(7)

    @property
    def taylor_term(self) -> bool:
        """Whether Ẇ keeps the −σ̄′Vᵀx̄ (Taylor-series) term."""
        return bool(self.params[5] != 0.0)

    @taylor_term.setter
    def taylor_term(self, on: bool) -> None:
        self.params[5] = 1.0 if on else 0.0

    def __init__(self, n_inputs: int, n_hidden: int, n_outputs: int = 1, *,
                 input_offset=None, input_scale=None, bias_v: float = 1.0,
                 bias_w: float = 1.0, gamma_w: float = 1.0, gamma_v: float = 1.0,
                 kappa: float = 0.1, w_max: float = 10.0, v_max: float = 10.0,
                 taylor_term: bool = True, V: np.ndarray | None = None,
                 W: np.ndarray | None = None, seed: int = 0, init_scale: float = 1.0):
        if n_inputs < 1 or n_hidden < 1 or n_outputs < 1:
            raise ValueError("network: n_inputs, n_hidden and n_outputs must be ≥ 1")
        if min(gamma_w, gamma_v, kappa) < 0.0 or not (w_max > 0.0 and v_max > 0.0):
            raise ValueError("network: need Γ_W, Γ_V, κ ≥ 0 and W_max, V_max > 0")
        self.n_inputs, self.n_hidden, self.n_outputs = n_inputs, n_hidden, n_outputs
        self._buf = np.zeros(_network_size(n_inputs, n_hidden, n_outputs))
        (self.params, self.input_offset, self._inv_scale, self.V, self.W, self.xbar, self.z,
         self.sigma, self.output, self._p_xbar, self._p_z, self._p_sigma, self.prediction,
         self.error, self._g, end) = _network_layout(self._buf, n_inputs, n_hidden, n_outputs)
        assert end == self._buf.size
        self.input_offset[:] = _vector(input_offset, n_inputs, 0.0, "input_offset")
        scale = _vector(input_scale, n_inputs, 1.0, "input_scale")
        if np.any(scale <= 0.0):
            raise ValueError("network: input_scale must be positive")
        self.input_scale = scale
        self._inv_scale[:] = 1.0 / scale
        self.params[:] = (bias_v, bias_w, gamma_w, gamma_v, kappa, 1.0 if taylor_term else 0.0,
                          w_max, v_max)
        rng = np.random.default_rng(seed)
        V0 = (np.asarray(V, dtype=np.float64) if V is not None
              else rng.uniform(-init_scale, init_scale, (n_inputs + 1, n_hidden)))
        W0 = (np.asarray(W, dtype=np.float64) if W is not None
              else np.zeros((n_hidden + 1, n_outputs)))
        if V0.shape != self.V.shape or W0.shape != self.W.shape:
            raise ValueError(f"network: V must be {self.V.shape} and W {self.W.shape}, got "
                             f"{V0.shape}, {W0.shape}")
        self.V[:] = V0
        self.W[:] = W0
        self.provenance: dict = {}
        self._n_in, self._n_h, self._n_out = n_inputs, n_hidden, n_outputs
        # compile (or load from cache) and run once so the first tick is not a compile
        x0 = self.input_offset.copy()
        self.predict(x0)
        self.step(x0, math.nan, 0.0)
        self.update(math.nan, 1.0)
        self.error[:] = 0.0

    def forward(self, x: np.ndarray) -> float:
        """Evaluate at x (float64, n_inputs); keep the activations; return output 0."""
        return _network_forward(x, self._buf, self._n_in, self._n_h, self._n_out, False)

    def predict(self, x: np.ndarray) -> float:
        """Evaluate at x into ``prediction`` without touching the learning state."""
        return _network_forward(x, self._buf, self._n_in, self._n_h, self._n_out, True)

    def update(self, xi: float | np.ndarray, dt: float) -> None:
        """One step of the update law with error ξ over ``dt`` s at the last ``forward`` point.

        A non-finite ξ or dt is skipped.
        """
        if not (dt > 0.0 and math.isfinite(dt)):
            return
        if isinstance(xi, np.ndarray):
            self.error[:] = xi
        else:
            self.error[0] = xi
        _network_update(self._buf, self._n_in, self._n_h, self._n_out, dt)

    def step(self, x: np.ndarray, xi: float, dt: float) -> float:
        """``update(xi, dt)`` then ``forward(x)`` in one compiled call (the estimator's tick)."""
        # a non-finite error makes the kernel skip the update step
        self.error[0] = xi if dt > 0.0 and math.isfinite(dt) else math.nan
        return _network_step(x, self._buf, self._n_in, self._n_h, self._n_out, dt)

    def weight_norms(self) -> tuple[float, float]:
        """(‖W‖_F, ‖V‖_F), for monitoring (allocates; not for the tick)."""
        return float(np.linalg.norm(self.W)), float(np.linalg.norm(self.V))


def _vector(v, n: int, default: float, name: str) -> np.ndarray:
    a = np.full(n, default) if v is None else np.array(v, dtype=np.float64).reshape(-1)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"network: {name} must be {n} finite numbers")
    return a


def float_outputs(net: OnlineNetwork, X: np.ndarray) -> np.ndarray:
    """Batch float reference ν(X) for rows of X (NumPy, allocates; for tools and tests)."""
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    xn = (X - net.input_offset) / net.input_scale
    z = net.bias_v * net.V[0] + xn @ net.V[1:]
    return net.bias_w * net.W[0] + np.tanh(z) @ net.W[1:]


# --------------------------------------------------------------------------- quantised form


class QuantisedNetwork:
    """Integer inference form of a network (see the module docstring for the formats).

    ``in_offset``/``in_gain`` (float64) map a raw input to Q1.14: ``x_q = ⌊(x − m)·g + ½⌋``;
    ``Vq`` int8 with scale 2^−v_exponent, ``bias1`` int32 at the layer-1 accumulator scale
    2^−(v_exponent+14); ``Wq`` int8 with scale 2^−w_exponent, ``bias2`` int32 at
    2^−(w_exponent+15); ``lut`` int16. ``predict(x)`` writes the integer work arrays ``xq``,
    ``acc1``, ``zq``, ``sq``, ``acc2`` and the dequantised ``output``; returns output 0.
    ``box_lo``/``box_hi``/``bound`` record the input box and the stated error bound. The arrays
    are views of one buffer per dtype.
    """

    def __init__(self, in_offset, in_gain, Vq, bias1, v_exponent: int, Wq, bias2,
                 w_exponent: int, lut, box_lo=None, box_hi=None, bound=None):
        Vq = np.asarray(Vq)
        Wq = np.asarray(Wq)
        if Vq.ndim != 2 or Wq.ndim != 2 or Wq.shape[0] != Vq.shape[1]:
            raise ValueError("quantised network: Vq must be (n_in, n_h) and Wq (n_h, n_out)")
        n_in, n_h = Vq.shape
        n_out = Wq.shape[1]
        if np.shape(lut) != (LUT_SIZE,):
            raise ValueError(f"quantised network: the tanh table must have {LUT_SIZE} entries")
        nf, n8, n32, n16 = _quantised_sizes(n_in, n_h, n_out)
        self._f64 = np.zeros(nf)
        self._i8 = np.zeros(n8, dtype=np.int8)
        self._i32 = np.zeros(n32, dtype=np.int32)
        self._i16 = np.zeros(n16, dtype=np.int16)
        (self.in_offset, self.in_gain, self.output, self.Vq, self.Wq, self.bias1, self.bias2,
         self.acc1, self.acc2, self.lut, self.xq, self.zq,
         self.sq) = _quantised_layout(self._f64, self._i8, self._i32, self._i16, n_in, n_h,
                                      n_out)
        try:
            self.in_offset[:] = in_offset
            self.in_gain[:] = in_gain
            self.Vq[:] = _exact_int(Vq, np.int8)
            self.Wq[:] = _exact_int(Wq, np.int8)
            self.bias1[:] = _exact_int(bias1, np.int32)
            self.bias2[:] = _exact_int(bias2, np.int32)
            self.lut[:] = _exact_int(lut, np.int16)
        except ValueError as exc:
            raise ValueError(f"quantised network: {exc}") from exc
        self.v_exponent = int(v_exponent)
        self.w_exponent = int(w_exponent)
        self.shift1 = self.v_exponent + INPUT_FRACTION_BITS - Z_FRACTION_BITS
        if self.shift1 < 0:
            raise ValueError("quantised network: layer-1 weights too large for the Q3.12 "
                             "pre-activation (v_exponent < −2)")
        self.out_scale = math.ldexp(1.0, -(self.w_exponent + SIGMA_FRACTION_BITS))
        _check_accumulator_range(self.Vq, self.bias1, 32768)
        _check_accumulator_range(self.Wq, self.bias2, 32767)
        self.n_inputs, self.n_hidden, self.n_outputs = n_in, n_h, n_out
        self.box_lo = None if box_lo is None else np.array(box_lo, dtype=np.float64)
        self.box_hi = None if box_hi is None else np.array(box_hi, dtype=np.float64)
        self.bound = None if bound is None else np.array(bound, dtype=np.float64)
        self.provenance: dict = {}
        self.predict(self.in_offset.copy())

    def predict(self, x: np.ndarray) -> float:
        """Quantised ν(x) for a raw float64 input of ``n_inputs``; returns output 0."""
        return _quantised_predict(x, self._f64, self._i8, self._i32, self._i16, self.n_inputs,
                                  self.n_hidden, self.n_outputs, self.shift1, self.out_scale)


def _exact_int(a, dtype) -> np.ndarray:
    """``a`` as ``dtype`` if every value is an integer in its range (no silent wrap)."""
    a = np.asarray(a)
    info = np.iinfo(dtype)
    if not (np.all(np.isfinite(a)) and np.all(a == np.round(a))
            and a.min(initial=0) >= info.min and a.max(initial=0) <= info.max):
        raise ValueError(f"values do not fit {np.dtype(dtype).name}")
    return a.astype(dtype)


def _check_accumulator_range(Wq: np.ndarray, bias: np.ndarray, max_act: int) -> None:
    worst = np.abs(Wq.astype(np.int64)).sum(axis=0) * max_act + np.abs(bias.astype(np.int64))
    if np.any(worst > _INT32_MAX):
        raise ValueError("quantised network: an int32 accumulator could overflow")


def tanh_table() -> np.ndarray:
    """int16 Q0.15 table of tanh at z = −8 + k/64, k = 0..1024 (round half up, ±32767)."""
    step = math.ldexp(1.0, LUT_STEP_BITS - Z_FRACTION_BITS)
    z = -8.0 + step * np.arange(LUT_SIZE)
    t = np.floor(np.tanh(z) * 2.0**SIGMA_FRACTION_BITS + 0.5)
    return np.clip(t, -32767, 32767).astype(np.int16)


def quantised_outputs(q: QuantisedNetwork, X: np.ndarray) -> np.ndarray:
    """Batch quantised ν(X), written independently of the kernel in NumPy int64 (for checks)."""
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
    return acc2 * q.out_scale


@dataclass(frozen=True)
class Quantisation:
    """Result of :func:`quantise`: the network, the stated bound and its empirical check."""

    network: QuantisedNetwork
    bound: np.ndarray  # worst-case |ν_q − ν| over the box, per output
    empirical: np.ndarray  # largest |ν_q − ν| seen on the check samples, per output
    samples: int


def _power_of_two_exponent(max_abs: float, limit: int = 127) -> int:
    """Largest e with max_abs·2^e ≤ limit (scale 2^−e)."""
    if max_abs <= 0.0:
        return 0
    return math.floor(math.log2(limit / max_abs))


def quantise(net: OnlineNetwork, box_lo, box_hi, *, check_samples: int = 4096,
             seed: int = 0) -> Quantisation:
    """Quantise ``net`` for inputs in the box ``[box_lo, box_hi]`` and bound the error.

    Bound, per output o (all quantities known after quantisation; δ = realised rounding errors,
    each at most half a step):

    * layer 1 on the box-normalised input x̂ ∈ [−1, 1]ⁿ (rounding 2^−15 per input), folded
      weights V′ (int8, error δV′) and int32 bias β (error ≤ 2^−(e_V+15)), requantised to Q3.12
      (≤ 2^−13): ``ε_z,j = Σ_i|δV′_ij| + 2^−15·Σ_i|V′_ij| + 2^−(e_V+15) + 2^−13``;
    * tanh: ``ε_σ,j = L_j·ε_z,j + ε_table`` with L_j the largest sech² over the reachable z_j
      range widened by ε_z,j (1 if it contains 0), and ε_table = entry rounding 2^−15 +
      interpolation rounding 2^−16 + interpolation error h²/8·max|tanh″| (h = 1/64) + clamping
      at |z| = 8 (1 − tanh(8 − 2^−12));
    * layer 2 with |σ̂| ≤ 1: ``bound_o = Σ_j|δW_jo| + Σ_j|W_jo|·ε_σ,j + 2^−(e_W+16)`` plus 10⁻¹²
      for the float64 reference's own rounding.

    The bound is then checked on the box corners and ``check_samples`` uniform points; a
    violation raises (it would be a bug in the derivation or the kernel).
    """
    lo = _vector(box_lo, net.n_inputs, 0.0, "box_lo")
    hi = _vector(box_hi, net.n_inputs, 0.0, "box_hi")
    if np.any(hi <= lo):
        raise ValueError("quantise: need box_lo < box_hi in every input")
    m = 0.5 * (lo + hi)
    h = 0.5 * (hi - lo)
    # fold the network's own normalisation and the box into layer 1: z = β + V′ᵀx̂
    Vf = net.V[1:] * (h / net.input_scale)[:, None]
    beta = net.bias_v * net.V[0] + ((m - net.input_offset) / net.input_scale) @ net.V[1:]
    e_v = _power_of_two_exponent(float(np.abs(Vf).max()))
    while True:
        Vq = np.clip(np.floor(Vf * 2.0**e_v + 0.5), -127, 127).astype(np.int8)
        b1 = np.floor(beta * 2.0**(e_v + INPUT_FRACTION_BITS) + 0.5)
        worst = np.abs(Vq.astype(np.int64)).sum(axis=0) * 32768 + np.abs(b1)
        if np.all(worst <= _INT32_MAX):
            break
        e_v -= 1
    Wf = net.W[1:]
    b2f = net.bias_w * net.W[0]
    e_w = _power_of_two_exponent(float(np.abs(Wf).max()))
    while True:
        Wq = np.clip(np.floor(Wf * 2.0**e_w + 0.5), -127, 127).astype(np.int8)
        b2 = np.floor(b2f * 2.0**(e_w + SIGMA_FRACTION_BITS) + 0.5)
        worst = np.abs(Wq.astype(np.int64)).sum(axis=0) * 32767 + np.abs(b2)
        if np.all(worst <= _INT32_MAX):
            break
        e_w -= 1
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
                 + lut_h**2 / 8.0 * _TANH_CURVATURE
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
    err = np.abs(quantised_outputs(q, X) - float_outputs(net, X)).max(axis=0)
    if np.any(err > bound):
        raise AssertionError(f"quantise: empirical error {err} exceeds the stated bound {bound}")
    return Quantisation(q, bound, err, len(X))


# --------------------------------------------------------------------------- weights files


def _float_arrays(net: OnlineNetwork) -> dict[str, np.ndarray]:
    return {"V": net.V, "W": net.W, "input_offset": net.input_offset,
            "input_scale": net.input_scale, "params": net.params}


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


def save_weights(path: str | Path, net: OnlineNetwork | QuantisedNetwork, *, command: str,
                 seed: int | None) -> str:
    """Write ``net`` to a versioned JSON weights file; return its SHA-256 checksum.

    ``command`` and ``seed`` record how the weights were made (e.g. the trainer's command line),
    so that a file can be reproduced.
    """
    if isinstance(net, OnlineNetwork):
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


def load_weights(path: str | Path) -> OnlineNetwork | QuantisedNetwork:
    """Read a weights file written by :func:`save_weights`, verifying format and checksum.

    The provenance is attached to the returned network as ``provenance``.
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
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, WeightsFileError):
            raise
        raise WeightsFileError(f"{path}: cannot read weights file: {exc}") from exc
    digest = weights_checksum(arrays)
    if digest != stated:
        raise WeightsFileError(f"{path}: checksum mismatch (file says {stated}, "
                               f"weights give {digest})")
    if kind == "float":
        p = arrays["params"]
        V, W = arrays["V"], arrays["W"]
        net: OnlineNetwork | QuantisedNetwork = OnlineNetwork(
            V.shape[0] - 1, V.shape[1], W.shape[1], input_offset=arrays["input_offset"],
            input_scale=arrays["input_scale"], bias_v=p[0], bias_w=p[1], gamma_w=p[2],
            gamma_v=p[3], kappa=p[4], taylor_term=bool(p[5]), w_max=p[6], v_max=p[7], V=V, W=W)
    elif kind == "quantised":
        e = arrays["exponents"]
        net = QuantisedNetwork(arrays["in_offset"], arrays["in_gain"], arrays["Vq"],
                               arrays["bias1"], int(e[0]), arrays["Wq"], arrays["bias2"],
                               int(e[1]), arrays["lut"], arrays.get("box_lo"),
                               arrays.get("box_hi"), arrays.get("bound"))
    else:
        raise WeightsFileError(f"{path}: unknown network kind {kind!r}")
    net.provenance = dict(doc.get("provenance", {}))
    return net
