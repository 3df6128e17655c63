"""Single-hidden-layer network ``ν = Wᵀσ̄(Vᵀx̄)`` with the bounded e-modification update law.

``x̄ = [b_v, x_n]`` is the normalised input ``x_n = (x − offset)/scale`` with a bias entry,
``σ̄ = [b_w, tanh(z)]`` the hidden layer (bounded activations) with a bias entry, ``z = Vᵀx̄``;
one output (the EPS's modelling error Δ̂ of one channel is a scalar).

The online update law (Calise / Yavrucuk, e-modification, ξ the estimation error = output −
target, implicit in the leakage term so that it is stable for any step):

    Ẇ = −Γ_W[(σ̄ − σ̄′Vᵀx̄)ξ + κ|ξ|W],   V̇ = −Γ_V[x̄ξWᵀσ̄′ + κ|ξ|V],

and a norm clip ‖W‖ ≤ W_max, ‖V‖_F ≤ V_max (a projection onto a ball) that bounds the weights
whatever ξ does. ``taylor_term = false`` drops the −σ̄′Vᵀx̄ term from Ẇ (the plain gradient
law, still with e-modification and the clip): it learns a static map faster; the full law is
the one with the Lyapunov argument in the literature.

The constants of the law and the initial weights are :data:`PARAMS`; the weights and the
activations are :data:`STATE` (fixed capacity: up to :data:`MAX_INPUTS` inputs and
:data:`MAX_HIDDEN` hidden units, the sizes in use in ``n_inputs``/``n_hidden``). The kernels
(:func:`forward`, :func:`predict`, :func:`update`, :func:`step`, :func:`reset`) allocate nothing
and never raise. :class:`Network` is a Python front end for tools and tests (the trainer, the
quantiser, the weights files); the firmware's tick calls the kernels on its own records.
"""

from __future__ import annotations

import math

import numpy as np

from subeps.firmware_py.record import F, Record, kernel, row_outputs

MAX_INPUTS = 4
MAX_HIDDEN = 16

PARAMS = Record("network_params", (
    F("n_inputs", "", "inputs in use", "i8", init=1, lo=1, hi=MAX_INPUTS),
    F("n_hidden", "", "hidden units in use", "i8", init=1, lo=1, hi=MAX_HIDDEN),
    F("input_offset", "in", "offset of the input normalisation", shape=(MAX_INPUTS,)),
    F("input_scale", "in", "scale of the input normalisation", shape=(MAX_INPUTS,), init=1.0),
    F("inv_scale", "1/in", "1/input_scale (the kernels multiply)", shape=(MAX_INPUTS,),
      init=1.0),
    F("bias_v", "1", "bias entry b_v of x̄", init=1.0),
    F("bias_w", "1", "bias entry b_w of σ̄", init=1.0),
    F("gamma_w", "1/s", "learning rate Γ_W", lo=0.0),
    F("gamma_v", "1/s", "learning rate Γ_V", lo=0.0),
    F("kappa", "1", "e-modification gain κ", lo=0.0),
    F("taylor_term", "", "Ẇ keeps the −σ̄′Vᵀx̄ term", "?"),
    F("w_max", "1", "norm clip of W", init=10.0, lo=0.0),
    F("v_max", "1", "norm clip of V", init=10.0, lo=0.0),
    F("V0", "1", "initial V (rows: bias, inputs)", shape=(MAX_INPUTS + 1, MAX_HIDDEN)),
    F("W0", "1", "initial W (rows: bias, hidden)", shape=(MAX_HIDDEN + 1,)),
), "Constants of a network and of its update law, and its initial weights.")

STATE = Record("network_state", (
    F("V", "1", "input weights (rows: bias, inputs)", shape=(MAX_INPUTS + 1, MAX_HIDDEN)),
    F("W", "1", "output weights (rows: bias, hidden)", shape=(MAX_HIDDEN + 1,)),
    F("xbar", "1", "x̄ of the last forward", shape=(MAX_INPUTS + 1,)),
    F("z", "1", "z of the last forward", shape=(MAX_HIDDEN,)),
    F("sigma", "1", "σ̄ of the last forward", shape=(MAX_HIDDEN + 1,)),
    F("output", "out", "ν of the last forward"),
    F("p_xbar", "1", "x̄ of the last predict", shape=(MAX_INPUTS + 1,)),
    F("p_z", "1", "z of the last predict", shape=(MAX_HIDDEN,)),
    F("p_sigma", "1", "σ̄ of the last predict", shape=(MAX_HIDDEN + 1,)),
    F("prediction", "out", "ν of the last predict"),
    F("error", "out", "ξ of the last update"),
    F("g", "1", "σ′(z)·Wξ of the last update", shape=(MAX_HIDDEN,)),
), "Weights and activations of a network.")


# --------------------------------------------------------------------------- kernels
@kernel
def _evaluate(p, V, W, x, xbar, z, sigma) -> float:
    n_in = p.n_inputs
    n_h = p.n_hidden
    xbar[0] = p.bias_v
    for i in range(n_in):
        xbar[i + 1] = (x[i] - p.input_offset[i]) * p.inv_scale[i]
    sigma[0] = p.bias_w
    for j in range(n_h):
        acc = 0.0
        for i in range(n_in + 1):
            acc += V[i, j] * xbar[i]
        z[j] = acc
        sigma[j + 1] = math.tanh(acc)
    acc = 0.0
    for k in range(n_h + 1):
        acc += W[k] * sigma[k]
    return acc


@kernel
def reset(s, p) -> None:
    """Weights to their initial values, activations to zero."""
    s.V[:] = p.V0
    s.W[:] = p.W0
    s.xbar[:] = 0.0
    s.z[:] = 0.0
    s.sigma[:] = 0.0
    s.p_xbar[:] = 0.0
    s.p_z[:] = 0.0
    s.p_sigma[:] = 0.0
    s.g[:] = 0.0
    s.output = 0.0
    s.prediction = 0.0
    s.error = 0.0


@kernel
def forward(s, p, x) -> float:
    """ν(x) (x: ``n_inputs`` floats); the activations are kept for the next :func:`update`.
    An input of the wrong length gives NaN."""
    if x.shape[0] != p.n_inputs:
        return math.nan
    s.output = _evaluate(p, s.V, s.W, x, s.xbar, s.z, s.sigma)
    return s.output


@kernel
def predict(s, p, x) -> float:
    """ν(x) into separate scratch, leaving the learning state alone (the dynamic-trim solver
    probes other points)."""
    if x.shape[0] != p.n_inputs:
        return math.nan
    s.prediction = _evaluate(p, s.V, s.W, x, s.p_xbar, s.p_z, s.p_sigma)
    return s.prediction


@kernel
def _learn(s, p, dt: float) -> None:
    """One step of the update law with ξ = ``s.error`` at the point of the last forward;
    a non-finite ξ or input skips it."""
    n_x = p.n_inputs + 1
    n_h = p.n_hidden
    V = s.V
    W = s.W
    xbar = s.xbar
    z = s.z
    sigma = s.sigma
    g = s.g
    xi = s.error
    xi_norm = 0.0
    xi_norm += xi * xi
    xi_norm = math.sqrt(xi_norm)
    cached = 0.0
    for i in range(n_x):
        cached += xbar[i]
    if not (xi_norm < math.inf and abs(cached) < math.inf):
        return
    # g_j = σ′(z_j)·W[j+1]·ξ, from the weights before this step
    for j in range(n_h):
        acc = 0.0
        acc += W[j + 1] * xi
        g[j] = (1.0 - sigma[j + 1] * sigma[j + 1]) * acc
    taylor = 1.0 if p.taylor_term else 0.0
    # W ← (W − dt·Γ_W·(σ̄ − σ̄′z)ξ) / (1 + dt·Γ_W·κ|ξ|)
    hw = dt * p.gamma_w
    leak = 1.0 / (1.0 + hw * p.kappa * xi_norm)
    for k in range(n_h + 1):
        if k == 0:
            r = sigma[0]
        else:
            r = sigma[k] - taylor * (1.0 - sigma[k] * sigma[k]) * z[k - 1]
        W[k] = (W[k] - hw * r * xi) * leak
    hv = dt * p.gamma_v
    leak = 1.0 / (1.0 + hv * p.kappa * xi_norm)
    for i in range(n_x):
        for j in range(n_h):
            V[i, j] = (V[i, j] - hv * xbar[i] * g[j]) * leak
    # projection onto the balls ‖W‖ ≤ w_max, ‖V‖_F ≤ v_max
    nw = 0.0
    for k in range(n_h + 1):
        nw += W[k] * W[k]
    nw = math.sqrt(nw)
    if nw > p.w_max:
        f = p.w_max / nw
        for k in range(n_h + 1):
            W[k] *= f
    nv = 0.0
    for i in range(n_x):
        for j in range(n_h):
            nv += V[i, j] * V[i, j]
    nv = math.sqrt(nv)
    if nv > p.v_max:
        f = p.v_max / nv
        for i in range(n_x):
            for j in range(n_h):
                V[i, j] *= f


@kernel
def update(s, p, xi: float, dt: float) -> None:
    """One step of the update law with error ξ over ``dt`` s at the last :func:`forward`
    point; a non-finite ξ or dt, or dt ≤ 0, is skipped."""
    if not (dt > 0.0 and abs(dt) < math.inf):
        return
    s.error = xi
    _learn(s, p, dt)


@kernel
def step(s, p, x, xi: float, dt: float) -> float:
    """:func:`update` with ξ over dt, then :func:`forward` at x (the estimator's tick)."""
    if x.shape[0] != p.n_inputs:
        return math.nan
    s.error = xi if dt > 0.0 and abs(dt) < math.inf else math.nan
    _learn(s, p, dt)
    return forward(s, p, x)


@kernel
def outputs(s, p, X, out) -> None:
    """ν of each row of X into ``out`` (through the predict scratch; tools and checks)."""
    for r in range(X.shape[0]):
        out[r] = predict(s, p, X[r])


# --------------------------------------------------------------------------- Python front end
def _vector(v, n: int, default: float, name: str) -> np.ndarray:
    a = np.full(n, default) if v is None else np.array(v, dtype=np.float64).reshape(-1)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"network: {name} must be {n} finite numbers")
    return a


def configure(p, n_inputs: int, n_hidden: int, *, input_offset=None, input_scale=None,
              bias_v: float = 1.0, bias_w: float = 1.0, gamma_w: float = 1.0,
              gamma_v: float = 1.0, kappa: float = 0.1, w_max: float = 10.0,
              v_max: float = 10.0, taylor_term: bool = True, V=None, W=None, seed: int = 0,
              init_scale: float = 1.0) -> None:
    """Fill the parameter record view ``p``: sizes, normalisation, the law's constants and the
    initial weights (V uniform in ±``init_scale`` from ``seed`` and W = 0 unless given; W may
    be given as (n_hidden + 1,) or (n_hidden + 1, 1)). Raises ValueError on bad values."""
    if not (1 <= n_inputs <= MAX_INPUTS and 1 <= n_hidden <= MAX_HIDDEN):
        raise ValueError(f"network: need 1 ≤ n_inputs ≤ {MAX_INPUTS} and 1 ≤ n_hidden ≤ "
                         f"{MAX_HIDDEN}, got {n_inputs}, {n_hidden}")
    if min(gamma_w, gamma_v, kappa) < 0.0 or not (w_max > 0.0 and v_max > 0.0):
        raise ValueError("network: need Γ_W, Γ_V, κ ≥ 0 and W_max, V_max > 0")
    offset = _vector(input_offset, n_inputs, 0.0, "input_offset")
    scale = _vector(input_scale, n_inputs, 1.0, "input_scale")
    if np.any(scale <= 0.0):
        raise ValueError("network: input_scale must be positive")
    rng = np.random.default_rng(seed)
    V0 = (np.asarray(V, dtype=np.float64) if V is not None
          else rng.uniform(-init_scale, init_scale, (n_inputs + 1, n_hidden)))
    W0 = (np.asarray(W, dtype=np.float64).reshape(-1) if W is not None
          else np.zeros(n_hidden + 1))
    if V0.shape != (n_inputs + 1, n_hidden) or W0.shape != (n_hidden + 1,):
        raise ValueError(f"network: V must be {(n_inputs + 1, n_hidden)} and W "
                         f"{(n_hidden + 1, 1)}, got {np.shape(V)}, {np.shape(W)}")
    if not (np.all(np.isfinite(V0)) and np.all(np.isfinite(W0))):
        raise ValueError("network: the weights must be finite")
    PARAMS.initialise(p)
    p["n_inputs"] = n_inputs
    p["n_hidden"] = n_hidden
    p["input_offset"][:n_inputs] = offset
    p["input_scale"][:n_inputs] = scale
    p["inv_scale"][:n_inputs] = 1.0 / scale
    for name, value in (("bias_v", bias_v), ("bias_w", bias_w), ("gamma_w", gamma_w),
                        ("gamma_v", gamma_v), ("kappa", kappa), ("w_max", w_max),
                        ("v_max", v_max)):
        p[name] = value
    p["taylor_term"] = bool(taylor_term)
    p["V0"][:n_inputs + 1, :n_hidden] = V0
    p["W0"][:n_hidden + 1] = W0


def _param(name: str) -> property:
    """A float field of the parameter record as an attribute of a front end."""
    return property(lambda self: float(self.p[name]),
                    lambda self, v: self.p.__setitem__(name, v))


class Network:
    """A network with its own records (tools and tests): the kernels behind a small API.

    ``forward(x)``, ``predict(x)``, ``update(xi, dt)``, ``step(x, xi, dt)`` as the kernels;
    ``V``, ``W`` (shape (n_hidden + 1, 1)), ``input_offset``, ``input_scale`` are views of the
    records; the law's constants are attributes. ``params``/``state`` are the 1-element record
    arrays, ``p``/``s`` their views.
    """

    n_outputs = 1

    def __init__(self, n_inputs: int, n_hidden: int, n_outputs: int = 1, **kw):
        if n_outputs != 1:
            raise ValueError("network: one output only (the EPS's Δ̂ is a scalar)")
        self.params = PARAMS.new()
        self.state = STATE.new()
        self.p = self.params[0]
        self.s = self.state[0]
        configure(self.p, n_inputs, n_hidden, **kw)
        self.n_inputs, self.n_hidden = n_inputs, n_hidden
        self.provenance: dict = {}
        _reset_a(self.state, self.params)
        self.V = self.s["V"][:n_inputs + 1, :n_hidden]
        self.W = self.s["W"][:n_hidden + 1].reshape(n_hidden + 1, 1)
        self.input_offset = self.p["input_offset"][:n_inputs]
        self.input_scale = self.p["input_scale"][:n_inputs]

    bias_v = _param("bias_v")
    bias_w = _param("bias_w")
    gamma_w = _param("gamma_w")
    gamma_v = _param("gamma_v")
    kappa = _param("kappa")
    w_max = _param("w_max")
    v_max = _param("v_max")

    @property
    def taylor_term(self) -> bool:
        return bool(self.p["taylor_term"])

    @taylor_term.setter
    def taylor_term(self, on: bool) -> None:
        self.p["taylor_term"] = bool(on)

    @property
    def params_vector(self) -> np.ndarray:
        """bias_v, bias_w, Γ_W, Γ_V, κ, taylor (1/0), W_max, V_max (the weights file's
        ``params``)."""
        return np.array([self.bias_v, self.bias_w, self.gamma_w, self.gamma_v, self.kappa,
                         1.0 if self.taylor_term else 0.0, self.w_max, self.v_max])

    def forward(self, x: np.ndarray) -> float:
        return _forward_a(self.state, self.params, x)

    def predict(self, x: np.ndarray) -> float:
        return _predict_a(self.state, self.params, x)

    def update(self, xi, dt: float) -> None:
        _update_a(self.state, self.params, float(np.asarray(xi).reshape(-1)[0]), dt)

    def step(self, x: np.ndarray, xi: float, dt: float) -> float:
        return _step_a(self.state, self.params, x, xi, dt)

    def outputs(self, X: np.ndarray) -> np.ndarray:
        """ν of each row of X (allocates; tools)."""
        return row_outputs(_outputs_a, self.state, self.params, X)

    def weight_norms(self) -> tuple[float, float]:
        """(‖W‖, ‖V‖_F), for monitoring (allocates)."""
        return float(np.linalg.norm(self.W)), float(np.linalg.norm(self.V))


# kernels on the 1-element arrays (a Python call with arrays is far cheaper than with views)
@kernel
def _reset_a(s, p):
    reset(s[0], p[0])


@kernel
def _forward_a(s, p, x):
    return forward(s[0], p[0], x)


@kernel
def _predict_a(s, p, x):
    return predict(s[0], p[0], x)


@kernel
def _update_a(s, p, xi, dt):
    update(s[0], p[0], xi, dt)


@kernel
def _step_a(s, p, x, xi, dt):
    return step(s[0], p[0], x, xi, dt)


@kernel
def _outputs_a(s, p, X, out):
    outputs(s[0], p[0], X, out)
