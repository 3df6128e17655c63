"""Quantised single-hidden-layer network: the firmware's inference form of ``ν = Wᵀσ̄(Vᵀx̄)``.

Integer-only, so bit-exact and deterministic:

* inputs → int16 Q1.14 on the network's input box: ``x_q = ⌊(x − m)·g + ½⌋`` (``in_offset``
  m, ``in_gain`` g; NaN → 0, saturated to int16, i.e. ±2 boxes);
* layer 1: int8 weights ``Vq`` with scale 2^−v_exponent, int32 biases ``bias1`` at the
  accumulator scale 2^−(v_exponent+14), int32 accumulation (ranges proven when the network is
  built); requantised to the pre-activation ``z_q`` in int16 Q3.12 ([−8, 8)) by a round-half-up
  arithmetic shift of ``shift1 = v_exponent + 14 − 12``;
* tanh from an int16 → int16 Q0.15 table of :data:`LUT_SIZE` entries (spacing 2^−6 in z) with
  linear interpolation, round half up;
* layer 2: int8 weights ``Wq`` with scale 2^−w_exponent, int32 bias at 2^−(w_exponent+15),
  int32 accumulation, and one exact power-of-two dequantisation ``out_scale`` at the output.

:data:`PARAMS` holds the network (fixed capacity, as :mod:`network`), :data:`STATE` the integer
work values of the last evaluation. :func:`evaluate` is the kernel; :class:`QuantisedNetwork`
a Python front end for tools and tests (building one checks that every value fits its integer
type and that no accumulator can overflow). The network is made from a float one by
:mod:`quantiser`, with a stated bound on the difference; an independent NumPy implementation in
the tests checks the kernel bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from subeps.firmware_py.network import MAX_HIDDEN, MAX_INPUTS
from subeps.firmware_py.record import F, Record, kernel, row_outputs

INPUT_FRACTION_BITS = 14  # x_n ∈ [−1, 1] over the box → Q1.14 in int16 (±2 box before clamping)
Z_FRACTION_BITS = 12  # pre-activation z in int16, Q3.12: [−8, 8)
SIGMA_FRACTION_BITS = 15  # tanh output in int16, Q0.15, clamped to ±32767
LUT_STEP_BITS = 6  # table spacing 2^(6−12) = 1/64 in z; 1025 entries over [−8, 8]
LUT_SIZE = (1 << (16 - LUT_STEP_BITS)) + 1
INT32_MAX = 2**31 - 1

PARAMS = Record("quantised_params", (
    F("n_inputs", "", "inputs in use", "i8", init=1),
    F("n_hidden", "", "hidden units in use", "i8", init=1),
    F("v_exponent", "", "layer-1 weight scale 2^−v_exponent", "i8"),
    F("w_exponent", "", "layer-2 weight scale 2^−w_exponent", "i8"),
    F("shift1", "bit", "requantisation shift of layer 1", "i8"),
    F("out_scale", "out", "output per unit of the layer-2 accumulator"),
    F("in_offset", "in", "input box centre m", shape=(MAX_INPUTS,)),
    F("in_gain", "1/in", "2^14 / box half-width", shape=(MAX_INPUTS,)),
    F("Vq", "", "int8 layer-1 weights (inputs × hidden)", "i1", shape=(MAX_INPUTS, MAX_HIDDEN)),
    F("bias1", "", "int32 layer-1 biases", "i4", shape=(MAX_HIDDEN,)),
    F("Wq", "", "int8 layer-2 weights", "i1", shape=(MAX_HIDDEN,)),
    F("bias2", "", "int32 layer-2 bias", "i4", shape=(1,)),
    F("lut", "", "int16 Q0.15 tanh table", "i2", shape=(LUT_SIZE,)),
    F("box_lo", "in", "input box the bound holds on (NaN: not stated)", shape=(MAX_INPUTS,),
      init=math.nan),
    F("box_hi", "in", "", shape=(MAX_INPUTS,), init=math.nan),
    F("bound", "out", "stated worst-case |ν_q − ν| on the box (NaN: not stated)",
      init=math.nan),
), "A quantised network (integer weights, stated scales).")

STATE = Record("quantised_state", (
    F("xq", "", "quantised inputs, Q1.14", "i2", shape=(MAX_INPUTS,)),
    F("acc1", "", "layer-1 accumulators", "i4", shape=(MAX_HIDDEN,)),
    F("zq", "", "pre-activations, Q3.12", "i2", shape=(MAX_HIDDEN,)),
    F("sq", "", "activations, Q0.15", "i2", shape=(MAX_HIDDEN,)),
    F("acc2", "", "layer-2 accumulator", "i4", shape=(1,)),
    F("output", "out", "dequantised output"),
), "Integer work values of the last evaluation.")


@kernel
def evaluate(s, p, x) -> float:
    """Quantised ν(x) for a float input of ``n_inputs`` (wrong length: NaN)."""
    n_in = p.n_inputs
    if x.shape[0] != n_in:
        return math.nan
    n_h = p.n_hidden
    xq = s.xq
    for i in range(n_in):
        v = (x[i] - p.in_offset[i]) * p.in_gain[i]
        if not v == v:
            v = 0.0
        if v > 32767.0:
            v = 32767.0
        elif v < -32768.0:
            v = -32768.0
        xq[i] = np.int16(math.floor(v + 0.5))
    shift1 = p.shift1
    half1 = np.int32(1 << (shift1 - 1)) if shift1 > 0 else np.int32(0)
    lut = p.lut
    for j in range(n_h):
        acc = p.bias1[j]
        for i in range(n_in):
            acc = np.int32(acc + np.int32(p.Vq[i, j]) * np.int32(xq[i]))
        s.acc1[j] = acc
        t = (np.int64(acc) + half1) >> shift1
        if t > 32767:
            t = 32767
        elif t < -32768:
            t = -32768
        s.zq[j] = np.int16(t)
        u = np.int32(t) + np.int32(32768)
        idx = u >> LUT_STEP_BITS
        frac = u & ((1 << LUT_STEP_BITS) - 1)
        t0 = np.int32(lut[idx])
        t1 = np.int32(lut[idx + 1])
        s.sq[j] = np.int16(t0 + (((t1 - t0) * frac + (1 << (LUT_STEP_BITS - 1)))
                                 >> LUT_STEP_BITS))
    acc = p.bias2[0]
    for j in range(n_h):
        acc = np.int32(acc + np.int32(p.Wq[j]) * np.int32(s.sq[j]))
    s.acc2[0] = acc
    s.output = acc * p.out_scale
    return s.output


@kernel
def outputs(s, p, X, out) -> None:
    """Quantised ν of each row of X into ``out`` (tools and checks)."""
    for r in range(X.shape[0]):
        out[r] = evaluate(s, p, X[r])


# --------------------------------------------------------------------------- Python front end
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
    if np.any(worst > INT32_MAX):
        raise ValueError("quantised network: an int32 accumulator could overflow")


class QuantisedNetwork:
    """A quantised network with its own records (tools, tests, and the EPS's prior loader).

    Arguments as the formats in the module docstring: ``Vq`` (n_in, n_h) int8, ``Wq`` (n_h, 1)
    or (n_h,) int8, ``bias1`` (n_h,) and ``bias2`` (1,) int32, ``lut`` (LUT_SIZE,) int16;
    ``box_lo``/``box_hi``/``bound`` record the input box and the stated error bound. ``predict(x)``
    is :func:`evaluate`; the arrays are views of the records (``Wq`` shape (n_h, 1)).
    """

    n_outputs = 1

    def __init__(self, in_offset, in_gain, Vq, bias1, v_exponent: int, Wq, bias2,
                 w_exponent: int, lut, box_lo=None, box_hi=None, bound=None):
        Vq = np.asarray(Vq)
        Wq = np.asarray(Wq)
        if Wq.ndim == 1:
            Wq = Wq.reshape(-1, 1)
        if Vq.ndim != 2 or Wq.ndim != 2 or Wq.shape != (Vq.shape[1], 1):
            raise ValueError("quantised network: Vq must be (n_in, n_h) and Wq (n_h, 1)")
        n_in, n_h = Vq.shape
        if not (1 <= n_in <= MAX_INPUTS and 1 <= n_h <= MAX_HIDDEN):
            raise ValueError(f"quantised network: at most {MAX_INPUTS} inputs and "
                             f"{MAX_HIDDEN} hidden units, got {n_in}, {n_h}")
        if np.shape(lut) != (LUT_SIZE,):
            raise ValueError(f"quantised network: the tanh table must have {LUT_SIZE} entries")
        self.params = PARAMS.new()
        self.state = STATE.new()
        p = self.p = self.params[0]
        self.s = self.state[0]
        p["n_inputs"], p["n_hidden"] = n_in, n_h
        self.n_inputs, self.n_hidden = n_in, n_h
        self.in_offset = p["in_offset"][:n_in]
        self.in_gain = p["in_gain"][:n_in]
        self.Vq = p["Vq"][:n_in, :n_h]
        self.Wq = p["Wq"][:n_h].reshape(n_h, 1)
        self.bias1 = p["bias1"][:n_h]
        self.bias2 = p["bias2"]
        self.lut = p["lut"]
        self.xq = self.s["xq"][:n_in]
        self.acc1 = self.s["acc1"][:n_h]
        self.zq = self.s["zq"][:n_h]
        self.sq = self.s["sq"][:n_h]
        self.acc2 = self.s["acc2"]
        try:
            self.in_offset[:] = np.asarray(in_offset, dtype=np.float64).reshape(n_in)
            self.in_gain[:] = np.asarray(in_gain, dtype=np.float64).reshape(n_in)
            self.Vq[:] = _exact_int(Vq, np.int8)
            self.Wq[:] = _exact_int(Wq, np.int8)
            self.bias1[:] = _exact_int(np.reshape(bias1, n_h), np.int32)
            self.bias2[:] = _exact_int(np.reshape(bias2, 1), np.int32)
            self.lut[:] = _exact_int(lut, np.int16)
        except ValueError as exc:
            raise ValueError(f"quantised network: {exc}") from exc
        if not (np.all(np.isfinite(self.in_offset)) and np.all(np.isfinite(self.in_gain))):
            raise ValueError("quantised network: in_offset and in_gain must be finite")
        self.v_exponent = int(v_exponent)
        self.w_exponent = int(w_exponent)
        self.shift1 = self.v_exponent + INPUT_FRACTION_BITS - Z_FRACTION_BITS
        if self.shift1 < 0:
            raise ValueError("quantised network: layer-1 weights too large for the Q3.12 "
                             "pre-activation (v_exponent < −2)")
        self.out_scale = math.ldexp(1.0, -(self.w_exponent + SIGMA_FRACTION_BITS))
        p["v_exponent"], p["w_exponent"] = self.v_exponent, self.w_exponent
        p["shift1"], p["out_scale"] = self.shift1, self.out_scale
        _check_accumulator_range(self.Vq, self.bias1, 32768)
        _check_accumulator_range(self.Wq, self.bias2, 32767)
        if box_lo is not None:
            p["box_lo"][:n_in] = np.asarray(box_lo, dtype=np.float64).reshape(n_in)
        if box_hi is not None:
            p["box_hi"][:n_in] = np.asarray(box_hi, dtype=np.float64).reshape(n_in)
        self.bound = bound
        self.provenance: dict = {}

    @property
    def box_lo(self) -> np.ndarray | None:
        b = self.p["box_lo"][:self.n_inputs]
        return None if np.all(np.isnan(b)) else b

    @property
    def box_hi(self) -> np.ndarray | None:
        b = self.p["box_hi"][:self.n_inputs]
        return None if np.all(np.isnan(b)) else b

    @property
    def bound(self) -> np.ndarray | None:
        """The stated bound as a 1-element array (None if not stated)."""
        b = float(self.p["bound"])
        return None if math.isnan(b) else np.array([b])

    @bound.setter
    def bound(self, b) -> None:
        self.p["bound"] = math.nan if b is None else float(np.reshape(b, -1)[0])

    def predict(self, x: np.ndarray) -> float:
        """Quantised ν(x) for a float64 input of ``n_inputs``."""
        return _evaluate_a(self.state, self.params, x)

    def outputs(self, X: np.ndarray) -> np.ndarray:
        """Quantised ν of each row of X (allocates; tools)."""
        return row_outputs(_outputs_a, self.state, self.params, X)


@kernel
def _evaluate_a(s, p, x):
    return evaluate(s[0], p[0], x)


@kernel
def _outputs_a(s, p, X, out):
    outputs(s[0], p[0], X, out)
