"""The EPS's model error of one channel: Δ̂ = clip(Δ̂₀, ±prior_limit) + clip(Δ̂₁, ±bound), the
online part's bound min(online_limit, online_trim_limit·|a₀|) at the present speed.

Δ̂ is learnt online and also comes from a quantised network in the firmware; the update law
needs float weights, so the two roles are split:

* Δ̂₀, the **offline-trained prior**, is a quantised network (:mod:`quantised`;
  ``firmware_py/data/nn_<vehicle>_<channel>.json``, made by ``tools/train_nn.py``). It does not
  learn, and it is *trim-referenced*: ``Δ̂₀(y, ẏ, u, U) = ν_q(y, ẏ, u, U) − ν_q(y, 0, y, U)``.
  At a trim (ẏ = 0, y = u; each loop has integral action and settles on its order) the true Δ
  is 0, and so is Δ̂₀, exactly: it corrects the transient model (and the estimate) but never
  moves a settled dynamic-trim solution, only the slope the solver sees. Its quantisation
  error is at most twice the network's stated bound (two evaluations).
* Δ̂₁, a small float :mod:`network`, learns what remains online with the bounded update law;
  it sees ξ, the estimation error left *after* Δ̂₀.

Inputs x = (y, ẏ, u, U) in that order. A non-finite part counts as 0. ``has_prior`` /
``has_online`` switch a part off (Δ̂ = 0 with neither: a purely linear estimator).
"""

from __future__ import annotations

import math

from subeps.firmware_py import network, quantised
from subeps.firmware_py.arith import clip, finite
from subeps.firmware_py.record import F, Record, kernel

INPUTS = ("y", "y_rate", "command", "speed")

PARAMS = Record("model_error_params", (
    F("has_prior", "", "Δ̂₀ is in use", "?"),
    F("has_online", "", "Δ̂₁ is in use", "?"),
    F("prior_limit", "ÿ", "bound on |Δ̂₀| (units of ẏ for relative degree 1, else ÿ)",
      lo=0.0),
    F("online_limit", "ÿ", "bound on |Δ̂₁|", lo=0.0),
    F("online_trim_limit", "y", "... and on the trim shift |Δ̂₁/a₀| it may make", lo=0.0),
    F("prior", "", "the quantised prior network", quantised.PARAMS),
    F("online", "", "the online network", network.PARAMS),
), "The two parts of the model error of one channel.")

STATE = Record("model_error_state", (
    F("prior", "", "work values of the prior", quantised.STATE),
    F("online", "", "weights and activations of the online part", network.STATE),
    F("x0", "", "the trim point (y, 0, y, U) of the last prior evaluation", shape=(4,)),
    F("delta_prior", "ÿ", "Δ̂₀ of the last forward/step (clipped)"),
    F("delta_online", "ÿ", "Δ̂₁ of the last forward/step (clipped)"),
    F("online_bound", "ÿ", "the bound on |Δ̂₁| at the present speed (set by the estimator)",
      init=math.inf),
), "Work values of the model error of one channel.")


@kernel
def clip_delta(d: float, lim: float) -> float:
    """d limited to ±lim; a non-finite d counts as 0."""
    return clip(d, -lim, lim) if finite(d) else 0.0


@kernel
def set_speed(s, p, a0: float) -> None:
    """The bound on |Δ̂₁| at the present speed: ``online_limit``, or less where the linear
    model's stiffness a₀ is small (low speed), so that Δ̂₁ shifts a trim by at most
    ``online_trim_limit`` (Δ̂₁ learns from noisy measurements; at 4 kn the depth channel's
    a₀ is 3·10⁻⁵ /s², where 0.005 m/s² would move the trim by 170 m)."""
    s.online_bound = min(p.online_limit, p.online_trim_limit * abs(a0))


@kernel
def reset(s, p) -> None:
    """The online part back to its initial weights (bounded by ``online_limit`` until the
    estimator sets the speed's bound)."""
    network.reset(s.online, p.online)
    s.online_bound = p.online_limit


@kernel
def prior(s, p, x) -> float:
    """ν_q(x) − ν_q(y, 0, y, U): the trim-referenced prior, unclipped."""
    x0 = s.x0
    x0[0] = x[0]
    x0[1] = 0.0
    x0[2] = x[0]
    x0[3] = x[3]
    t = quantised.evaluate(s.prior, p.prior, x0)
    return quantised.evaluate(s.prior, p.prior, x) - t


@kernel
def _total(s, p, x, d1: float, keep: bool) -> float:
    d1 = clip_delta(d1, s.online_bound)
    d0 = 0.0
    if p.has_prior:
        d0 = clip_delta(prior(s, p, x), p.prior_limit)
    if keep:
        s.delta_prior = d0
        s.delta_online = d1
    return d0 + d1


@kernel
def forward(s, p, x) -> float:
    """Δ̂(x); the online part keeps its activations for learning; the parts are kept."""
    d1 = network.forward(s.online, p.online, x) if p.has_online else 0.0
    return _total(s, p, x, d1, True)


@kernel
def predict(s, p, x) -> float:
    """Δ̂(x) without touching the learning state or the kept parts (the solver's probes)."""
    d1 = network.predict(s.online, p.online, x) if p.has_online else 0.0
    return _total(s, p, x, d1, False)


@kernel
def step(s, p, x, xi: float, dt: float) -> float:
    """One update of Δ̂₁ with the estimation error ξ over dt (at the last forward's inputs),
    then :func:`forward` at x."""
    d1 = network.step(s.online, p.online, x, xi, dt) if p.has_online else 0.0
    return _total(s, p, x, d1, True)


@kernel
def at_trim(s, p, x, limit: float) -> float:
    """The estimator's Δ̂ at the trim probe x = (y_lim, 0, u, U): :func:`predict`, limited to
    ±``limit`` (the estimator's bound on the sum)."""
    return clip_delta(predict(s, p, x), limit)
