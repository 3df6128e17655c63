"""Representative instances of the EPS and autopilot blocks, and their per-tick calls.

Shared by the allocation test and the timing script (``python tests/firmware/timing.py``) so
both measure the same thing: a channel with a 4-input, 8-hidden network, the shipped sensor
limit table with ten fields, and inputs that take each method's main path.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from subeps.firmware_py.command_limiter import ChannelLimiter, CommandLimiter
from subeps.firmware_py.estimator import LimitParameterEstimator
from subeps.firmware_py.fixed_point import DynamicTrimSolver
from subeps.firmware_py.nn import OnlineNetwork, quantise
from subeps.firmware_py.pid import PID
from subeps.firmware_py.prefilter import CommandPrefilter
from subeps.firmware_py.schedule import SpeedSchedule
from subeps.firmware_py.validate import SensorValidator

FIELDS = ("depth", "depth_rate", "pitch", "pitch_rate", "roll", "roll_rate", "heading",
          "yaw_rate", "speed", "shaft_rpm")


def pitch_schedule() -> SpeedSchedule:
    """Closed-loop pitch channel as a second-order system ω(U), ζ = 0.7 (illustrative)."""
    speeds = (1.0, 3.0, 6.0, 10.0)
    omega = (0.15, 0.3, 0.45, 0.6)
    return SpeedSchedule(speeds, {"a0": [-w * w for w in omega],
                                  "a1": [-2 * 0.7 * w for w in omega],
                                  "b0": [w * w for w in omega], "c0": [0.0] * 4})


def channel_network(seed: int = 0) -> OnlineNetwork:
    """Network for Δ̂(y, ẏ, u, U) of the pitch channel."""
    return OnlineNetwork(4, 8, input_offset=[0.0, 0.0, 0.0, 5.0],
                         input_scale=[0.5, 0.1, 0.5, 5.0], gamma_w=5.0, gamma_v=2.0,
                         kappa=0.01, seed=seed)


def per_tick_calls() -> dict[str, Callable[[], object]]:
    """name → zero-argument call of one per-tick method with representative inputs."""
    calls: dict[str, Callable[[], object]] = {}

    pid = PID(0.8, 0.1, 2.0, -0.4, 0.4, derivative_filter=0.2)
    calls["PID.update"] = lambda: pid.update(0.1, 0.05, 0.02)

    pre = CommandPrefilter(0.3, 0.8, rate_limit=0.05)
    calls["CommandPrefilter.update"] = lambda: pre.update(0.2, 0.02)

    sched = pitch_schedule()
    calls["SpeedSchedule.at"] = lambda: sched.at(4.2)

    net = channel_network()
    x = np.array([0.1, 0.01, 0.12, 5.0])
    calls["OnlineNetwork.forward"] = lambda: net.forward(x)
    calls["OnlineNetwork.predict"] = lambda: net.predict(x)
    calls["OnlineNetwork.update"] = lambda: net.update(0.01, 0.02)

    q = quantise(channel_network(), [-0.5, -0.1, -0.5, 0.0], [0.5, 0.1, 0.5, 10.0]).network
    calls["QuantisedNetwork.predict"] = lambda: q.predict(x)

    solver = DynamicTrimSolver(u_min=-0.5, u_max=0.5, tolerance=1e-6)
    qx = np.array([0.35, 0.0, 0.0, 5.0])

    def delta_q(y: float, speed: float, u: float) -> float:
        qx[2] = u
        return q.predict(qx)

    calls["DynamicTrimSolver.solve (quantised Δ̂)"] = (
        lambda: solver.solve(0.35, -0.2, 0.2, 0.0, delta_q, 5.0, 0.0, 0.0))

    est = LimitParameterEstimator(pitch_schedule(), relative_degree=2, gain_y=1.0,
                                  gain_rate=2.0, u_min=-0.5, u_max=0.5,
                                  network=channel_network(1))
    calls["LimitParameterEstimator.update"] = lambda: est.update(0.1, 0.01, 0.12, 5.0, 0.02)
    calls["LimitParameterEstimator.dynamic_trim"] = est.dynamic_trim
    calls["LimitParameterEstimator.upper_limit_command (warm)"] = (
        lambda: est.upper_limit_command(0.35, 0.0))

    def cold_limit() -> float:
        est.lower.converged = False  # forget the warm start: solve from the present order
        return est.lower_limit_command(-0.35, 0.0)

    calls["LimitParameterEstimator.lower_limit_command (cold)"] = cold_limit

    lim = CommandLimiter(
        ChannelLimiter("depth", u_min=0.0, u_max=400.0, rate_limit=1.0, hysteresis=1.0,
                       advisory_margin=5.0),
        ChannelLimiter("pitch", u_min=-0.5, u_max=0.5, rate_limit=0.05, hysteresis=0.01,
                       advisory_margin=0.05),
        ChannelLimiter("speed", u_min=-5.0, u_max=12.0, rate_limit=0.5, hysteresis=0.1,
                       advisory_margin=0.5, hard=False))
    calls["ChannelLimiter.update"] = lambda: lim.pitch.update(0.36, -0.35, 0.35, 0.02)
    calls["CommandLimiter.update (3 channels)"] = lambda: lim.update(
        120.0, 20.0, 250.0, 0.36, -0.35, 0.35, 8.0, -4.0, 10.0, 0.02)

    val = SensorValidator(FIELDS)
    frame = np.array([100.0, 0.1, 0.05, 0.0, 0.0, 0.0, 1.0, 0.0, 5.0, 120.0])
    clock = [0.0]

    def validate() -> int:
        clock[0] += 0.02
        return val.validate(frame, clock[0], clock[0])

    calls["SensorValidator.validate"] = validate
    assert math.isfinite(est.update(0.1, 0.01, 0.12, 5.0, 0.02))
    return calls
