"""Plots of an SOE: the diagram (speed against depth) and the edge runs' time histories."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from subeps.firmware_py.signals import KNOT_MPS  # noqa: E402
from subeps.tools.soe.table import casualty_title  # noqa: E402

COLORS = {"jam_dive": "tab:red", "jam_rise": "tab:green", "sail_jam_dive": "tab:orange",
          "sail_jam_rise": "tab:olive", "rudder_jam": "tab:purple", "flooding_fwd": "tab:blue",
          "flooding_mid": "tab:cyan", "flooding_aft": "navy"}
SHORT = {"jam_dive": "JD", "jam_rise": "JR", "sail_jam_dive": "SD", "sail_jam_rise": "SR",
         "rudder_jam": "RJ", "flooding_fwd": "Ff", "flooding_mid": "Fm", "flooding_aft": "Fa"}


def _arr(values) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def _subtitle(table: dict) -> str:
    spec = table["spec"]
    parts = [f"{len(table['casualties'])} casualties"]
    fl = spec.get("flooding", {})
    if fl.get("enabled"):
        parts.append(f"flooding {fl['hole_area_m2']:g} m² every compartment")
    parts.append(f"|pitch| ≤ {table['peak_pitch_deg']:g}°, |heel| ≤ {table['peak_heel_deg']:g}°")
    rob = table["robust"]
    if rob is not None:
        parts.append(f"robust: {rob['share']:g} of {rob['samples']} samples with "
                     f"{rob['confidence_achieved']:.2f} confidence (seed {rob['seed']})")
    return "; ".join(parts)


def plot_diagram(table: dict, path: Path) -> Path:
    """The SOE diagram: speed (kn) on x, depth (m, down) on y; the nominal and robust
    boundaries with the band between them, every casualty's edges, and at each speed the
    casualty that limits the (robust) deep boundary."""
    U = np.array(table["speed_kn"], dtype=float)
    nom, rob = table["nominal"], table["robust"]
    zmax, zmin = _arr(nom["z_max_m"]), _arr(nom["z_min_m"])
    limit = table["limit_depth_m"]
    fig, ax = plt.subplots(figsize=(12.5, 7.0), dpi=110, layout="constrained")
    safe = np.isfinite(zmax) & np.isfinite(zmin)
    if rob is not None:
        rmax, rmin = _arr(rob["z_max_m"]), _arr(rob["z_min_m"])
        rsafe = np.isfinite(rmax) & np.isfinite(rmin)
        ax.fill_between(U, np.where(rsafe, rmin, np.nan), np.where(rsafe, rmax, np.nan),
                        where=rsafe, color="tab:olive", alpha=0.25,
                        label="robust safe operating envelope")
        ax.fill_between(U, np.where(safe & rsafe, rmax, np.nan), np.where(safe, zmax, np.nan),
                        where=safe, color="tab:orange", alpha=0.25, hatch="//",
                        label="nominal only: the band the model uncertainty costs")
        ax.plot(U[rsafe], rmax[rsafe], color="k", lw=2.4,
                label=f"robust deep boundary ({rob['share']:g} share)")
        ax.plot(U[rsafe], rmin[rsafe], color="k", lw=1.4, ls="--",
                label="robust shallow boundary")
        ax.plot(U[safe], zmax[safe], color="0.35", lw=1.4, label="nominal deep boundary")
        lim_names, lim_z = rob["limiting_casualty"], rmax
    else:
        ax.fill_between(U, np.where(safe, zmin, np.nan), np.where(safe, zmax, np.nan),
                        where=safe, color="tab:olive", alpha=0.25,
                        label="safe operating envelope")
        ax.plot(U[safe], zmax[safe], color="k", lw=2.2, label="SOE deep boundary z_max")
        ax.plot(U[safe], zmin[safe], color="k", lw=1.4, ls="--",
                label="SOE shallow boundary z_min")
        lim_names, lim_z = nom["limiting_casualty"], zmax
    for name, c in table["casualties"].items():
        col = COLORS.get(name)
        deep = np.where(np.array(c["z_max_open"], dtype=bool), np.nan, _arr(c["z_max_m"]))
        shallow = np.where(np.array(c["z_min_open"], dtype=bool), np.nan, _arr(c["z_min_m"]))
        title = casualty_title(name)
        if np.isfinite(deep).any():
            ax.plot(U, deep, color=col, marker="o", ms=3, lw=1.0, alpha=0.8,
                    label=f"{SHORT.get(name, name)}: {title}")
        if np.isfinite(shallow).any():
            ax.plot(U, shallow, color=col, marker="^", ms=3, lw=1.0, ls=":", alpha=0.8,
                    label=None if np.isfinite(deep).any() else f"{SHORT.get(name, name)}: "
                                                               f"{title} (shallow)")
        none = ~np.isfinite(_arr(c["z_max_m"]))
        if none.any():
            ax.plot(U[none], np.full(none.sum(), limit * 0.04), ls="none", marker="x",
                    color=col, ms=8, mew=2, label=f"{title}: unsafe at every depth")
    for x, z, n in zip(U, lim_z, lim_names, strict=True):
        if n is not None and np.isfinite(z):
            ax.annotate(SHORT.get(n, n), (x, z), textcoords="offset points", xytext=(0, 6),
                        ha="center", fontsize=7, color=COLORS.get(n, "k"), fontweight="bold")
    ax.axhline(limit, color="tab:red", ls="--", lw=1.2)
    ax.text(U[0], limit, f" limit depth {limit:g} m", va="bottom", ha="left", color="tab:red")
    floor = table["floor_m"]
    ax.axhline(floor, color="0.4", ls=":", lw=1.0)
    ax.text(U[-1], floor, f"floor {floor:g} m ", va="bottom", ha="right", color="0.3")
    bsafe = np.isfinite(_arr(table["z_max_m"]))
    for k, x in enumerate(U[~bsafe]):
        ax.axvspan(x - 0.5 * _step(U), x + 0.5 * _step(U), color="0.5", alpha=0.15,
                   label="no safe depth" if k == 0 else None)
    vmax = table["speed_limits"]["max_kn"]
    if vmax is not None:
        ax.axvline(vmax, color="tab:purple", lw=1.2, ls="-.",
                   label=f"SOE speed limit {vmax:g} kn")
    ax.set_xlim(U[0] - 0.5, U[-1] + 0.5)
    ax.set_ylim(limit * 1.08, 0.0)
    ax.set_xlabel("speed U (kn)")
    ax.set_ylabel("depth z (m), positive down")
    ax.set_title(f"SOE of {table['vehicle']['name']} — spec '{table['spec_name']}' (labels: the "
                 f"casualty that limits the {'robust ' if rob is not None else ''}deep "
                 f"boundary)\n{_subtitle(table)}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7.5, framealpha=0.9)
    fig.savefig(path)
    plt.close(fig)
    return path


def _step(U: np.ndarray) -> float:
    return float(np.min(np.diff(U))) if U.size > 1 else 1.0


def plot_histories(raw: dict, table: dict, path: Path) -> Path:
    """Depth, pitch and speed against time of the edge runs that bound the SOE (the limiting
    casualty's edge at every speed), one column per (casualty, edge)."""
    present = {k for r in raw["results"] for k in r["histories"]}
    order = [f"{c}:{e}" for c in table["casualties"] for e in ("deep", "shallow")]
    keys = [k for k in order if k in present] + sorted(present - set(order))
    ncol = max(1, len(keys))
    width = 3.0 * ncol + 1.5
    # a fixed layout: constrained layout measured every tick label of the ~40 axes and took
    # 2 of the 3.5 s this figure cost (the SOE's 10 s budget includes its plots)
    fig, axes = plt.subplots(3, ncol, figsize=(width, 8.5), dpi=100, sharex="col",
                             squeeze=False)
    fig.subplots_adjust(left=0.75 / width, right=1.0 - 1.4 / width, bottom=0.07, top=0.91,
                        wspace=0.45, hspace=0.12)
    speeds = np.array(table["speed_kn"], dtype=float)
    cmap = plt.get_cmap("viridis")
    norm = plt.Normalize(speeds.min(), max(speeds.max(), speeds.min() + 1e-9))
    for j, key in enumerate(keys):
        name, edge = key.split(":")
        for r in raw["results"]:
            h = r["histories"].get(key)
            if h is None:
                continue
            cols = h["columns"]
            a = np.array(h["rows"], dtype=float)
            t = a[:, cols.index("t_s")]
            kw = {"color": cmap(norm(r["speed_kn"])), "lw": 1.8 if h["limiting"] else 0.8,
                  "alpha": 1.0 if h["limiting"] else 0.55}
            axes[0, j].plot(t, a[:, cols.index("z_m")], **kw)
            axes[1, j].plot(t, np.degrees(a[:, cols.index("theta_rad")]), **kw)
            axes[2, j].plot(t, a[:, cols.index("u_mps")] / KNOT_MPS, **kw)
        axes[0, j].set_title(f"{casualty_title(name)}: {edge} edge", fontsize=10)
        axes[0, j].invert_yaxis()
        line = (table["spec"]["criteria"]["broach_m"] if edge == "shallow"
                else table["limit_depth_m"])
        if line is not None:
            axes[0, j].axhline(line, color="tab:red", ls="--", lw=1)
        for sgn in (1, -1):
            axes[1, j].axhline(sgn * table["peak_pitch_deg"], color="tab:red", ls="--", lw=1)
        axes[0, j].set_ylabel("depth (m)")
        axes[1, j].set_ylabel("pitch θ (deg)")
        axes[2, j].set_ylabel("speed u (kn)")
        axes[2, j].set_xlabel("time (s)")
        for i in range(3):
            axes[i, j].grid(alpha=0.3)
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=norm)
    cax = fig.add_axes((1.0 - 0.9 / width, 0.25, 0.18 / width, 0.5))
    fig.colorbar(sm, cax=cax, label="start speed (kn)")
    fig.suptitle(f"{table['vehicle']['name']}: the nominal edge runs that bound the SOE (the "
                 "limiting casualty's run at each speed)", fontsize=11)
    fig.savefig(path)
    plt.close(fig)
    return path
