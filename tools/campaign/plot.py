"""Campaign plots: the findings on the SOE diagram, and histograms of margins and delays.

``campaign_soe.png``: the SOE table's deep and shallow boundaries (and the EPS margins) over
speed, every run's worst point in normal mode (grey), every SOE exit at its worst point (red ×),
every false alarm where it sounded (orange ▲) and every failed recovery where its casualty
struck (purple ●). ``campaign_hist.png``: the worst SOE margin per run, and the detection delay
per casualty kind against the SOE spec's allowed delay.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_soe(doc: dict, env, path: Path) -> Path:
    plt = _plt()
    v = doc["verdicts"]
    fig, ax = plt.subplots(figsize=(11, 6))
    u = np.linspace(env.speed_kn[0], env.speed_kn[-1], 400)
    ax.plot(u, env.z_max(u), "k-", label="SOE deep boundary z_max")
    ax.plot(u, env.z_min(u), "k-", lw=0.8, label="SOE shallow boundary z_min")
    ax.plot(u, env.z_hi(u), "k--", lw=0.8, label="less the EPS margins")
    ax.plot(u, env.z_lo(u), "k--", lw=0.8)
    ax.axhline(env.criteria["limit_depth_m"], color="r", lw=0.6, ls=":", label="limit depth")

    def pts(items):
        a = np.array([(p["speed_kn"], p["depth_m"]) for p in items if p], float)
        return a.reshape(-1, 2)

    worst = pts(x["exit"]["worst_at"] for x in v)
    ax.plot(worst[:, 0], worst[:, 1], ".", color="0.7", ms=3, label="worst point per run")
    ex = pts(x["exit"]["worst_at"] for x in v if "soe_exit" in x["failures"])
    fa = pts(x["false_alarm"]["at"] for x in v if "false_alarm" in x["failures"])
    fr = pts(x["recovery"]["at_onset"] for x in v if "failed_recovery" in x["failures"])
    ax.plot(ex[:, 0], ex[:, 1], "rx", ms=8, label=f"SOE exit ({len(ex)})")
    ax.plot(fa[:, 0], fa[:, 1], "^", color="tab:orange", ms=7, label=f"false alarm ({len(fa)})")
    ax.plot(fr[:, 0], fr[:, 1], "o", color="tab:purple", mfc="none", ms=8,
            label=f"failed recovery, at onset ({len(fr)})")
    ax.invert_yaxis()
    ax.set_xlabel("speed [kn]")
    ax.set_ylabel("depth [m]")
    ax.set_title(f"campaign {doc['spec']['name']}: {doc['vehicle']}, seed {doc['seed']}, "
                 f"{doc['done']} runs")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_histograms(doc: dict, path: Path) -> Path:
    plt = _plt()
    v = doc["verdicts"]
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    m = [x["exit"]["worst_soe_margin_m"] for x in v if x["exit"]["worst_soe_margin_m"] is not None]
    ax[0].hist(m, bins=40, color="tab:blue")
    ax[0].axvline(0.0, color="r", lw=1)
    ax[0].set_xlabel("worst SOE margin per run, normal mode, before any casualty [m]")
    ax[0].set_ylabel("runs")
    kinds = sorted({x["detection"]["kind"] for x in v if x["detection"]})
    for k in kinds:
        d = [x["detection"]["detection_delay_s"] for x in v if x["detection"]
             and x["detection"]["kind"] == k and x["detection"]["detection_delay_s"] is not None]
        if d:
            ax[1].hist(d, bins=30, histtype="step", lw=1.5, label=k)
    allowed = sorted({x["detection"]["allowed_delay_s"] for x in v if x["detection"]})
    for a in allowed:
        ax[1].axvline(a, color="r", lw=0.8, ls="--")
    ax[1].set_xlabel("detection delay [s] (dashed: allowed)")
    ax[1].set_ylabel("casualties")
    if kinds:
        ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
