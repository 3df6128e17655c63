"""``subeps plant``: run a plant scenario on its own (no firmware) and report it.

Scenarios are the casualties the SOE is built from, flown open loop from a level trim:
``crash_stop`` (full astern from speed), ``jam`` (stern planes jam at full dive, then crash stop,
sail planes full rise and blow after a delay), ``blow`` (emergency blow from depth) and
``flooding`` (a hole opens, no recovery). Writes ``trajectory.csv``, ``summary.json`` and
``plant.png`` to ``--out`` and prints the summary.

With ``--link mavlink|can`` it is instead the plant *process* of a SIL run: ``--scenario`` is
then a scenario TOML and the plant serves the firmware over the link (see ``hil.plant_process``).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from subeps.firmware_py.signals import KNOT_MPS
from subeps.sim.simulate import Event, Trajectory, simulate
from subeps.sim.trim import trim_level
from subeps.sim.vehicle import load_vehicle

SCENARIOS = ("crash_stop", "jam", "blow", "flooding")


def scenario_events(vehicle, name: str, delay_s: float, hole_m2: float) -> list[Event]:
    """The timed inputs of a named plant scenario (casualty at t = 10 s)."""
    vals = vehicle.values
    rpm_max = vals["shaft"]["rpm_max"]
    blow_all = {f"blow_{t['name']}": 1.0 for t in vals["mbt"]}
    if name == "crash_stop":
        return [Event(10.0, {"rpm_cmd": -rpm_max})]
    if name == "jam":
        return [Event(10.0, {"stern_plane_jammed": 1.0,
                             "stern_plane_jam_rad": vals["stern_plane"]["max_rad"]}),
                Event(10.0 + delay_s, {"rpm_cmd": -rpm_max,
                                       "sail_plane_cmd_rad": -vals["sail_plane"]["max_rad"],
                                       **blow_all})]
    if name == "blow":
        return [Event(10.0, blow_all)]
    if name == "flooding":
        return [Event(10.0, {"hole_area_m2_mid": hole_m2})]
    raise ValueError(f"unknown scenario {name!r}; scenarios: {', '.join(SCENARIOS)}")


def summarise(tr: Trajectory, vehicle) -> dict:
    u = tr["u_mps"]
    z = tr["z_m"]
    summary = {
        "vehicle": vehicle.name,
        "duration_s": float(tr.t[-1]),
        "max_depth_m": float(z.max()),
        "min_depth_m": float(z.min()),
        "final_depth_m": float(z[-1]),
        "max_abs_pitch_deg": float(np.degrees(np.abs(tr["theta_rad"]).max())),
        "max_speed_kn": float(u.max() / KNOT_MPS),
        "min_speed_kn": float(u.min() / KNOT_MPS),
        "limit_depth_m": vehicle.values["limits"]["test_depth_m"],
    }
    if (u < 0).any() and u[0] > 0:
        i = int(np.argmax(u < 0))
        summary["stopping_time_s"] = float(tr.t[i] - 10.0)
        summary["head_reach_m"] = float(tr["x_m"][i] - tr["x_m"][np.searchsorted(tr.t, 10.0)])
    return summary


def plot(tr: Trajectory, summary: dict, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(tr.t, tr["z_m"], label="depth")
    ax[0].axhline(summary["limit_depth_m"], color="r", ls="--", label="limit depth")
    ax[0].invert_yaxis()
    ax[0].set_ylabel("depth [m]")
    ax[0].legend(loc="best")
    ax[1].plot(tr.t, np.degrees(tr["theta_rad"]), label="pitch θ")
    ax[1].plot(tr.t, np.degrees(tr["stern_plane_rad"]), label="stern plane δs (+dive)")
    ax[1].plot(tr.t, np.degrees(tr["sail_plane_rad"]), label="sail plane δb (+dive)")
    ax[1].set_ylabel("angle [deg]")
    ax[1].legend(loc="best")
    ax[2].plot(tr.t, tr["u_mps"] / KNOT_MPS, label="speed u")
    ax2 = ax[2].twinx()
    ax2.plot(tr.t, tr["shaft_rpm"], color="tab:orange", label="shaft")
    ax2.set_ylabel("shaft [rpm]")
    ax[2].set_ylabel("speed [kn]")
    ax[2].axhline(0.0, color="k", lw=0.5)
    for name in tr.state_names:
        if name.startswith("tank_air_kg_"):
            ax[3].plot(tr.t, tr[name], label=name.replace("_", " "))
        if name.startswith("flood_water_m3_") and tr[name].max() > 0:
            ax[3].plot(tr.t, tr[name], ls="--", label=name.replace("_", " ") + " [m³]")
    ax[3].set_ylabel("air [kg] / water [m³]")
    ax[3].set_xlabel("time [s]")
    ax[3].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    if args.link:
        from subeps.hil.plant_process import run_cli

        return run_cli(args)
    if args.scenario not in SCENARIOS:
        print(f"subeps plant: unknown scenario {args.scenario!r}; demos: {', '.join(SCENARIOS)} "
              "(or give --link with a scenario file)")
        return 2
    vehicle = load_vehicle(args.vehicle)
    trim = trim_level(vehicle, args.speed_kn, args.depth_m)
    events = scenario_events(vehicle, args.scenario, args.delay_s, args.hole_m2)
    tr = simulate(vehicle, trim.x, trim.u, args.dt, args.duration_s, events,
                  record_every=max(1, int(round(0.5 / args.dt))))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = {"scenario": args.scenario, "speed_kn": args.speed_kn, "depth_m": args.depth_m,
               **summarise(tr, vehicle)}
    tr.to_csv(out / "trajectory.csv")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    plot(tr, summary, out / "plant.png",
         f"{vehicle.name}: {args.scenario} from {args.speed_kn:g} kn at {args.depth_m:g} m")
    width = max(len(k) for k in summary)
    for k, val in summary.items():
        shown = f"{val:.2f}" if isinstance(val, float) and math.isfinite(val) else val
        print(f"  {k:<{width}}  {shown}")
    print(f"  wrote {out / 'trajectory.csv'}, {out / 'summary.json'}, {out / 'plant.png'}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("plant", help="run a plant scenario (crash stop, jam, blow, flooding)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--vehicle", default="suboff70", help="shipped vehicle name or .toml path")
    p.add_argument("--scenario", default="crash_stop",
                   help=f"demo: {', '.join(SCENARIOS)}; with --link: a scenario TOML")
    p.add_argument("--speed-kn", type=float, default=15.0)
    p.add_argument("--depth-m", type=float, default=100.0)
    p.add_argument("--duration-s", type=float, default=240.0)
    p.add_argument("--dt", type=float, default=0.05, help="RK4 step [s]")
    p.add_argument("--delay-s", type=float, default=10.0, help="jam recovery delay [s]")
    p.add_argument("--hole-m2", type=float, default=0.05, help="flooding hole area [m²]")
    p.add_argument("--out", default="runs/plant", help="output folder")
    g = p.add_argument_group("plant process (SIL)")
    g.add_argument("--link", choices=("mavlink", "can"), default=None,
                   help="run as the plant process of a SIL scenario over this link")
    g.add_argument("--port", type=int, default=14560, help="firmware HIL UDP port (mavlink)")
    g.add_argument("--interface", default="", help="python-can interface (can)")
    g.add_argument("--channel", default="", help="CAN channel, e.g. 127.0.0.1:PORT")
    g.add_argument("--realtime", action="store_true", help="pace with the wall clock")
    p.set_defaults(func=run)
