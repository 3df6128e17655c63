"""In-process firmware-against-plant harness for tests (the SIL runs the same over links)."""

from __future__ import annotations

import math

import numpy as np

from subeps.firmware_py.io import COMMAND_FIELDS, SENSOR_FIELDS


def sensor_vector(v, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    """The firmware's sensor vector from the plant's true state (no noise)."""
    si = v.state_index
    u, vv, w = x[si["u_mps"]], x[si["v_mps"]], x[si["w_mps"]]
    phi, th = x[si["phi_rad"]], x[si["theta_rad"]]
    p, q, r = x[si["p_radps"]], x[si["q_radps"]], x[si["r_radps"]]
    vals = {"depth": x[si["z_m"]],
            "depth_rate": -u * math.sin(th) + vv * math.cos(th) * math.sin(phi)
            + w * math.cos(th) * math.cos(phi),
            "pitch": th, "pitch_rate": q, "roll": phi, "roll_rate": p,
            "heading": (x[si["psi_rad"]] + math.pi) % (2 * math.pi) - math.pi,
            "yaw_rate": r, "speed": u, "shaft_rpm": x[si["shaft_rpm"]]}
    for i, name in enumerate(SENSOR_FIELDS):
        out[i] = vals[name]
    return out


def noisy_vectors(reading, x: np.ndarray, v, s: np.ndarray, fb: np.ndarray) -> None:
    """Sensor and feedback vectors from a ``SensorModel`` reading, as the firmware process
    builds them from a sensor frame (depth rate from the noisy attitude and log speed and the
    frame's velocities)."""
    r, si = reading.as_dict(), v.state_index
    th, ph, u = r["pitch_rad"], r["roll_rad"], r["speed_mps"]
    s[:] = (r["depth_m"], -u * math.sin(th) + x[si["v_mps"]] * math.cos(th) * math.sin(ph)
            + x[si["w_mps"]] * math.cos(th) * math.cos(ph), th, r["q_radps"], ph, r["p_radps"],
            (r["yaw_rad"] + math.pi) % (2 * math.pi) - math.pi, r["r_radps"], u, r["shaft_rpm"])
    fb[:] = r["stern_plane_rad"], r["sail_plane_rad"], r["rudder_rad"]


def feedback_vector(v, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    si = v.state_index
    out[0], out[1], out[2] = x[si["stern_plane_rad"]], x[si["sail_plane_rad"]], x[si["rudder_rad"]]
    return out


def apply_commands(v, cmd: np.ndarray, u: np.ndarray) -> None:
    for i, name in enumerate(COMMAND_FIELDS):
        u[v.input_index[name]] = cmd[i]


def run(v, fw, x0, u0, duration_s, events=(), record=True, sensors=None, extra=None):
    """Fly the plant with the firmware for ``duration_s``; events are (t, callable(fw, u)).
    ``sensors``: a ``sim.sensors.SensorModel`` for noisy readings (default: the true state).
    Rows: t, the first 16 states, the commands, mode, failsafe, then ``extra(fw, x)`` if given
    (a tuple of values, recorded after the tick)."""
    x, u = x0.copy(), u0.copy()
    s = np.zeros(len(SENSOR_FIELDS))
    fb = np.zeros(3)
    dt = fw.dt
    pending = sorted(events, key=lambda e: e[0])
    hist = []
    for k in range(int(round(duration_s / dt))):
        t = k * dt
        while pending and pending[0][0] <= t + 1e-9:
            pending.pop(0)[1](fw, u)
        if sensors is None:
            sensor_vector(v, x, s)
            feedback_vector(v, x, fb)
        else:
            noisy_vectors(sensors.measure(t, x), x, v, s, fb)
        fw.tick(t, s, t, fb)
        apply_commands(v, fw.cmd, u)
        if record:
            hist.append((t, *x[:16], *fw.cmd, fw.mode, fw.failsafe,
                         *(extra(fw, x) if extra is not None else ())))
        v.step_inplace(x, u, dt, 1)
    return x, np.array(hist)
