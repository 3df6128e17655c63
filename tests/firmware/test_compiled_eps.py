"""The compiled EPS paths are bit-identical to the plain-Python definitions they replace.

* ``ModelErrorNetwork.forward/predict/step`` (one compiled call: prior pair + online part)
  against Δ̂ = clip(ν_q(x) − ν_q(y, 0, y, U)) + clip(Δ̂₁) built from the parts' own methods;
* the compiled dynamic-trim solve (``LimitParameterEstimator`` with a ``ModelErrorNetwork``)
  against ``DynamicTrimSolver.solve`` with the estimator's Python Δ̂ callback, every status field;
* ``SpeedSchedule.at`` (repeated-x shortcut, segment search from the last segment) against a
  fresh interpolation.
"""

import copy
import math

import numpy as np
import pytest

from subeps.firmware_py.eps import build_eps
from subeps.firmware_py.nn import _network_layout
from subeps.firmware_py.schedule import SpeedSchedule

FIELDS = ("u_lim", "converged", "status", "iterations", "residual", "slope", "relaxation",
          "failures")


def _clip(d, lim):
    if not math.isfinite(d):
        return 0.0
    return d if -lim <= d <= lim else (lim if d > 0.0 else -lim)


def _clone(o):
    """An independent copy of an OnlineNetwork whose views are views of its own buffer."""
    c = copy.copy(o)
    c._buf = o._buf.copy()
    (c.params, c.input_offset, c._inv_scale, c.V, c.W, c.xbar, c.z, c.sigma, c.output,
     c._p_xbar, c._p_z, c._p_sigma, c.prediction, c.error, c._g,
     _) = _network_layout(c._buf, o._n_in, o._n_h, o._n_out)
    return c


def _reference_delta(net, x):
    """The pre-compiled definition: prior via two QuantisedNetwork.predict calls."""
    d0 = 0.0
    if net.prior is not None:
        x0 = np.array([x[0], 0.0, x[0], x[3]])
        t = net.prior.predict(x0)
        d0 = _clip(net.prior.predict(x) - t, net.prior_limit)
    d1 = net.online.predict(x) if net.online is not None else 0.0
    return d0 + _clip(d1, net.online_limit)


@pytest.mark.parametrize("prior", [True, False])
def test_model_error_network_matches_its_parts(prior):
    eps = build_eps("suboff70", 0.05, prior=prior)
    rng = np.random.default_rng(3)
    for est in (eps.depth, eps.pitch, eps.speed):
        net = est.network
        lo, hi = est.upper.u_min, est.upper.u_max
        for _ in range(300):
            x = np.array([rng.uniform(lo, hi), rng.normal() * 0.1, rng.uniform(lo, hi),
                          rng.uniform(0.0, 10.0)])
            assert repr(net.predict(x)) == repr(_reference_delta(net, x))
            # step: the same update applied to a copy of the online part, then the parts
            ref_online = _clone(net.online)
            xi = rng.normal() * 0.01
            got = net.step(x, xi, 0.05)
            want_online = _clip(ref_online.step(x, xi, 0.05), net.online_limit)
            assert np.array_equal(ref_online._buf, net.online._buf)
            d0 = 0.0
            if net.prior is not None:
                x0 = np.array([x[0], 0.0, x[0], x[3]])
                d0 = _clip(net.prior.predict(x) - net.prior.predict(x0), net.prior_limit)
            assert repr(got) == repr(d0 + want_online)
            assert net.delta_online == want_online and net.delta_prior == d0


@pytest.mark.parametrize("prior", [True, False])
def test_compiled_solve_matches_python_solver(prior):
    a = build_eps("suboff70", 0.05, prior=prior)
    b = build_eps("suboff70", 0.05, prior=prior)
    rng = np.random.default_rng(7)
    for ea, eb in ((a.depth, b.depth), (a.pitch, b.pitch), (a.speed, b.speed)):
        assert ea._compiled
        eb._compiled = False                      # the DynamicTrimSolver.solve path
        lo, hi = ea.upper.u_min, ea.upper.u_max
        for k in range(1500):
            speed = rng.uniform(0.0, 11.0)
            cmd = rng.uniform(lo, hi)
            y_lim = rng.uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo))
            u_safe = rng.uniform(lo, hi) if k % 7 else math.nan
            for e in (ea, eb):
                e._coefficients(speed)
                e.speed = speed
                e.command = cmd
                e.upper.converged = bool(k % 3)    # warm start from the last solution or not
            ra = ea.upper_limit_command(y_lim, u_safe)
            rb = eb.upper_limit_command(y_lim, u_safe)
            assert repr(ra) == repr(rb)
            for f in FIELDS:
                va, vb = getattr(ea.upper, f), getattr(eb.upper, f)
                assert type(va) is type(vb) and repr(va) == repr(vb), (f, va, vb)


def test_schedule_shortcuts_match_a_fresh_interpolation():
    bp = [0.5, 1.0, 2.5, 4.0, 6.0, 9.0]
    cols = {"a": [1.0, -2.0, 3.5, 0.25, 7.0, -1.0], "b": [0.1, 0.2, 0.3, 0.5, 0.8, 1.3]}
    s = SpeedSchedule(bp, cols)
    rng = np.random.default_rng(0)
    xs = list(rng.uniform(-1.0, 10.0, 2000)) + bp + [x for x in bp for _ in range(2)]
    xs += [math.nan, 3.0, 3.0, math.inf, 3.0, -0.0, 0.0]
    for x in xs:
        s.at(x)
        if not math.isfinite(x):
            continue
        fresh = SpeedSchedule(bp, cols)
        fresh.at(x)
        assert repr(s.values) == repr(fresh.values), x
