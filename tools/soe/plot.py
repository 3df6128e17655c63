"""Plots of an SOE: the diagram (speed against depth) and the edge runs' time histories."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from subeps.sim.trim import KNOT  # noqa: E402
from subeps.tools.soe.table import CASUALTY_TITLES  # noqa: E402

COLORS = {"jam_dive": "tab:red", "flooding": "tab:blue", "jam_rise": "tab:green"}


def _arr(values) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def _subtitle(table: dict) -> str:
    sc = table["scenarios"]
    parts = []
    if "jam_dive" in sc:
        d = sc["jam_dive"]
        parts.append(f"jam {np.degrees(d['fault']['stern_plane_jam_rad']):.0f}° dive, "
                     f"{d['delay_s']:g} s")
    if "flooding" in sc:
        f = sc["flooding"]
        (hole, area), = f["fault"].items()
        parts.append(f"flooding {area:g} m² {hole.rsplit('_', 1)[-1]}, {f['delay_s']:g} s")
    if "jam_rise" in sc:
        r = sc["jam_rise"]
        parts.append(f"jam {abs(np.degrees(r['fault']['stern_plane_jam_rad'])):.0f}° rise, "
                     f"{r['delay_s']:g} s")
    parts.append(f"|pitch| ≤ {table['peak_pitch_deg']:g}°")
    return "; ".join(parts)


def plot_diagram(table: dict, path: Path) -> Path:
    """The SOE diagram: speed (kn) on x, depth (m, down) on y, boundaries and safe region."""
    U = np.array(table["speed_kn"], dtype=float)
    zmax, zmin = _arr(table["z_max_m"]), _arr(table["z_min_m"])
    limit = table["limit_depth_m"]
    fig, ax = plt.subplots(figsize=(11.5, 6.5), dpi=110, layout="constrained")
    safe = np.isfinite(zmax) & np.isfinite(zmin)
    ax.fill_between(U, np.where(safe, zmin, np.nan), np.where(safe, zmax, np.nan),
                    where=safe, color="tab:olive", alpha=0.25, step=None,
                    label="safe operating envelope")
    ax.plot(U[safe], zmax[safe], color="k", lw=2.2, label="SOE deep boundary z_max")
    ax.plot(U[safe], zmin[safe], color="k", lw=1.4, ls="--", label="SOE shallow boundary z_min")
    for name, c in table["casualties"].items():
        col = COLORS.get(name, None)
        title = CASUALTY_TITLES.get(name, name)
        deep = _arr(c["z_max_m"])
        shallow = _arr(c["z_min_m"])
        if name == "jam_rise":
            ax.plot(U, shallow, color=col, marker="^", ms=4, lw=1.3,
                    label=f"{title}: broach boundary")
            cut = np.where(np.array(c["z_max_open"], dtype=bool), np.nan, deep)
            if np.isfinite(cut).any():
                ax.plot(U, cut, color=col, marker="v", ms=4, lw=1.0, ls=":",
                        label=f"{title}: pitch limit (deeper starts)")
        else:
            ax.plot(U, deep, color=col, marker="o", ms=4, lw=1.3, label=f"{title}: z_max")
        none = ~np.isfinite(deep)
        if none.any():
            ax.plot(U[none], np.full(none.sum(), limit * 0.04), ls="none", marker="x",
                    color=col, ms=8, mew=2, label=f"{title}: unsafe at every depth")
    ax.axhline(limit, color="tab:red", ls="--", lw=1.2)
    ax.text(U[0], limit, f" limit depth {limit:g} m", va="bottom", ha="left", color="tab:red")
    floor = table["spec"]["limits"]["floor_m"]
    ax.axhline(floor, color="0.4", ls=":", lw=1.0)
    ax.text(U[-1], floor, f"floor {floor:g} m ", va="bottom", ha="right", color="0.3")
    for k, x in enumerate(U[~safe]):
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
    ax.set_title(f"SOE of {table['vehicle']['name']} — spec '{table['spec_name']}'\n"
                 f"{_subtitle(table)}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9)
    fig.savefig(path)
    plt.close(fig)
    return path


def _step(U: np.ndarray) -> float:
    return float(np.min(np.diff(U))) if U.size > 1 else 1.0


def plot_histories(raw: dict, table: dict, path: Path) -> Path:
    """Depth, pitch and speed against time of the casualties' edge runs at every speed, one
    column per (casualty, edge); bold lines are the limiting runs."""
    order = [f"{c}:{e}" for c in ("jam_dive", "flooding", "jam_rise")
             for e in (("shallow", "deep") if c == "jam_rise" else ("deep", "shallow"))]
    present = {k for r in raw["results"] for k in r["histories"]}
    keys = [k for k in order if k in present] + sorted(present - set(order))
    fig, axes = plt.subplots(3, max(1, len(keys)), figsize=(4.2 * max(1, len(keys)) + 1.5, 8.5),
                             dpi=100, sharex="col", squeeze=False, layout="constrained")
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
            axes[2, j].plot(t, a[:, cols.index("u_mps")] / KNOT, **kw)
        axes[0, j].set_title(f"{CASUALTY_TITLES.get(name, name)}: {edge} edge", fontsize=10)
        axes[0, j].invert_yaxis()
        line = (table["spec"]["criteria"]["broach_m"] if name == "jam_rise" and edge == "shallow"
                else table["limit_depth_m"] if edge == "deep" and name != "jam_rise" else None)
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
    fig.colorbar(sm, ax=axes, label="start speed (kn)", shrink=0.6)
    fig.suptitle(f"{table['vehicle']['name']}: runs from the edges of each casualty's safe band "
                 "(bold: the run that limits the SOE at that speed)", fontsize=11)
    fig.savefig(path)
    plt.close(fig)
    return path
