"""The campaign report: ``campaign.json``, ``campaign.md`` and ``failures/*.toml``.

``campaign.json`` is deterministic — the same bytes in process, on local processes and on Dask,
fresh or resumed — because it holds only the spec, the seed, the envelope's provenance, the
per-run verdicts in index order and totals computed from them; wall times and µs per tick go to
``campaign_run.json``. Totals carry 95 % Clopper–Pearson bounds: ``ci95`` two-sided and
``upper95`` one-sided (for 0 events in n trials ``upper95`` = 1 − 0.05^(1/n) ≈ 3/n).

Each failing run is written as a scenario file under ``failures/`` (its description says which
classes it failed), which ``subeps sil --scenario FILE`` flies and ``subeps campaign --replay
FILE`` flies and judges again.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from subeps.tools.campaign.spec import public, spec_digest
from subeps.tools.campaign.verdict import FAILURE_CLASSES

SCHEMA = "subeps.campaign"
SCHEMA_VERSION = 1


def clopper_pearson(k: int, n: int) -> dict:
    """Rate k/n with the 95 % Clopper–Pearson two-sided interval and one-sided upper bound."""
    from scipy.stats import beta

    if n <= 0:
        return {"count": k, "n": n, "rate": None, "ci95": [None, None], "upper95": None}
    lo = 0.0 if k == 0 else float(beta.ppf(0.025, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(0.975, k + 1, n - k))
    up = 1.0 if k == n else float(beta.ppf(0.95, k + 1, n - k))
    return {"count": k, "n": n, "rate": k / n, "ci95": [lo, hi], "upper95": up}


def _median(xs):
    return float(np.median(xs)) if len(xs) else None


def totals(verdicts: list[dict]) -> dict:
    """Counts per verdict class with their denominators and bounds, and per-casualty tables."""
    n = len(verdicts)
    det = [v["detection"] for v in verdicts if v["detection"]]
    must = [d for d in det if d["must_detect"]]
    rec = [v["recovery"] for v in verdicts if v["recovery"] and v["recovery"]
           ["inside_soe_at_onset"]]
    judged_exit = [v for v in verdicts if (v["exit"]["judged_s"] or 0) > 0]
    orders = [o for v in verdicts for o in v["restriction"]["orders"]]
    fails = {c: sum(1 for v in verdicts if c in v["failures"]) for c in FAILURE_CLASSES}
    out = {
        "runs": n,
        "soe_exit": clopper_pearson(fails["soe_exit"], len(judged_exit)),
        "false_alarm": clopper_pearson(fails["false_alarm"], n),
        "missed": clopper_pearson(fails["missed"], len(must)),
        "late": clopper_pearson(fails["late"], len(must)),
        "misidentified": clopper_pearson(fails["misidentified"],
                                         sum(1 for d in det if d["detected"])),
        "failed_recovery": clopper_pearson(fails["failed_recovery"], len(rec)),
        "lost_after_surface": clopper_pearson(
            sum(1 for r in rec if r.get("after_surface", {}).get("lost")), len(rec)),
        "restriction": clopper_pearson(sum(1 for o in orders if not o["reached"]), len(orders)),
        "restriction_runs": clopper_pearson(fails["restriction"], n),
        "loop_error": clopper_pearson(fails["loop_error"], n),
        "failing_runs": sum(1 for v in verdicts if v["failures"]),
        "soe_exit_by_side": {side: sum(1 for v in verdicts if "soe_exit" in v["failures"]
                                       and v["exit"].get("side") == side)
                             for side in ("deep", "shallow", "pitch")},
        "soe_exit_by_fault": {f: sum(1 for v in verdicts if "soe_exit" in v["failures"]
                                     and (f in v["faults"] if f != "none" else not v["faults"]))
                              for f in ("none", "sensor_dropout", "sensor_bias",
                                        "sensor_stuck", "link_loss")},
        "restriction_by_cause": {
            "eps": sum(1 for o in orders if not o["reached"] and (o.get("eps_cut") or 0.0)
                       > 0.5 * o["shortfall"]),
            "loops": sum(1 for o in orders if not o["reached"] and (o.get("eps_cut") or 0.0)
                         <= 0.5 * o["shortfall"])},
        "exposure": {
            "judged_normal_s": float(sum(v["exit"]["judged_s"] or 0.0 for v in verdicts)),
            "soe_exit_s": float(sum(v["exit"]["soe_exit_s"] or 0.0 for v in verdicts)),
            "pitch_exit_s": float(sum(v["exit"]["pitch_exit_s"] or 0.0 for v in verdicts)),
            "worst_soe_margin_m": min((v["exit"]["worst_soe_margin_m"] for v in verdicts
                                       if v["exit"]["worst_soe_margin_m"] is not None),
                                      default=None),
            "worst_pitch_margin_deg": min((v["exit"]["worst_pitch_margin_deg"] for v in verdicts
                                           if v["exit"]["worst_pitch_margin_deg"] is not None),
                                          default=None)},
        "orders": {"inside": sum(v["restriction"]["inside_orders"] for v in verdicts),
                   "judged": len(orders),
                   "worst_shortfall": {ax: max((o["shortfall"] for o in orders
                                                if o["axis"] == ax and not o["reached"]),
                                               default=0.0)
                                       for ax in ("depth", "speed", "pitch")}},
        "counters": {k: int(sum(v["counters"][k] for v in verdicts))
                     for k in ("failsafe_entries", "internal_errors", "loop_errors",
                               "stale_steps", "ticks")},
        "activity_median_dps": {k: _median([v["activity"][k] for v in verdicts
                                            if v["activity"][k] is not None])
                                for k in ("stern_plane_rms_rate_dps", "sail_plane_rms_rate_dps",
                                          "rudder_rms_rate_dps")},
    }
    kinds = sorted({d["kind"] for d in det})
    by_kind = {}
    for k in kinds:
        ds = [d for d in det if d["kind"] == k]
        rs = [v["recovery"] for v in verdicts if v["detection"] and v["detection"]["kind"] == k
              and v["recovery"] and v["recovery"]["inside_soe_at_onset"]]
        delays = [d["detection_delay_s"] for d in ds if d["detection_delay_s"] is not None]
        by_kind[k] = {"runs": len(ds), "must_detect": sum(d["must_detect"] for d in ds),
                      "detected": sum(d["detected"] for d in ds),
                      "missed": sum(d["missed"] for d in ds),
                      "late": sum(d["late"] for d in ds),
                      "misidentified": sum(d["misidentified"] for d in ds),
                      "allowed_delay_s": min(d["allowed_delay_s"] for d in ds),
                      "allowed_delay_max_s": max(d["allowed_delay_s"] for d in ds),
                      "delay_median_s": _median(delays),
                      "delay_max_s": max(delays) if delays else None,
                      "inside_soe_at_onset": len(rs),
                      "failed_recovery": sum(r["failed"] for r in rs)}
    out["by_casualty"] = by_kind
    return out


def build(spec: dict, env, vehicle: str, seed: int, runs: int, done: dict[int, dict]) -> dict:
    """The campaign.json document from the runs done (by index)."""
    verdicts = [done[i]["verdict"] for i in sorted(done)]
    return {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "vehicle": vehicle,
            "seed": seed, "runs": runs, "done": len(verdicts), "complete": len(verdicts) == runs,
            "spec": public(spec), "spec_sha256": spec_digest(spec),
            "envelope": env.provenance(), "totals": totals(verdicts),
            "failures": [{"index": v["index"], "name": v["name"], "failures": v["failures"],
                          "file": f"failures/{v['name']}.toml"}
                         for v in verdicts if v["failures"]],
            "verdicts": verdicts}


def write_failures(doc: dict, spec: dict, env, out: Path) -> list[Path]:
    """Each failing run as a scenario file under ``out/failures/`` (re-sampled: the same)."""
    from dataclasses import replace

    from subeps.hil.scenario import write_scenario
    from subeps.tools.campaign.sample import sample_run

    folder = out / "failures"
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for f in doc["failures"]:
        sc, _ = sample_run(spec, env, doc["seed"], f["index"])
        path = folder / f"{sc.name}.toml"
        desc = (f"campaign {spec['name']} (vehicle {doc['vehicle']}, seed {doc['seed']}) run "
                f"{f['index']} failed: {', '.join(f['failures'])}; replay: subeps campaign "
                f"--replay {path.name}")
        write_scenario(replace(sc, description=desc), path)
        paths.append(path)
    return paths


def _fmt_rate(c: dict) -> str:
    if not c["n"]:
        return f"{c['count']} / 0 | — | — |"
    lo, hi = c["ci95"]
    return (f"{c['count']} / {c['n']} | {c['rate']:.4f} | [{lo:.4f}, {hi:.4f}] "
            f"(≤ {c['upper95']:.4f}) |")


def markdown(doc: dict, wall: dict | None = None) -> str:
    """campaign.md: the table a safety reviewer reads."""
    t = doc["totals"]
    lines = [f"# Campaign `{doc['spec']['name']}`: {doc['vehicle']}, seed {doc['seed']}, "
             f"{doc['done']} of {doc['runs']} runs" + ("" if doc["complete"] else
                                                        " (**incomplete**)"), "",
             doc["spec"]["description"], "",
             f"SOE table `{doc['envelope']['soe_table']['path']}` (sha256 "
             f"{doc['envelope']['soe_table']['sha256'][:12]}…), limit depth "
             f"{doc['envelope']['criteria']['limit_depth_m']:g} m, peak pitch "
             f"{doc['envelope']['criteria']['peak_pitch_deg']:g}°, EPS margins "
             f"{doc['envelope']['eps_margins']['depth_margin_m']:g} m deep / "
             f"{doc['envelope']['eps_margins']['depth_shallow_margin_m']:g} m shallow.", "",
             "| verdict class | events / trials | rate | 95 % CI (one-sided upper) | must be |",
             "|---|---|---|---|---|"]
    rows = [("SOE exit (normal mode, no casualty)", "soe_exit", "0"),
            ("false alarm (recovery with no casualty)", "false_alarm", "0"),
            ("missed detection", "missed", "0"),
            ("late detection (past the SOE spec's delay)", "late", "0"),
            ("misidentified casualty", "misidentified", "0"),
            ("failed recovery (struck inside the SOE)", "failed_recovery", "0"),
            ("lost once surfaced (after the SOE's window; reported)", "lost_after_surface", "—"),
            ("needless restriction (judged inside orders)", "restriction", "0"),
            ("runs with a needless restriction", "restriction_runs", "0"),
            ("loop errors", "loop_error", "0")]
    for title, key, must in rows:
        lines.append(f"| {title} | {_fmt_rate(t[key])} {must} |")
    e = t["exposure"]
    lines += ["", "SOE exits by side: " + ", ".join(f"{k} {n}" for k, n in
                                                     t["soe_exit_by_side"].items())
              + "; by the faults in the run: " + ", ".join(f"{k} {n}" for k, n in
                                                          t["soe_exit_by_fault"].items())
              + ". Needless restrictions made by the EPS's cut (over half the shortfall): "
              f"{t['restriction_by_cause']['eps']}, by the loops: "
              f"{t['restriction_by_cause']['loops']}.",
              "", f"Judged normal-mode time {e['judged_normal_s'] / 3600:.2f} h; outside the SOE "
              f"{e['soe_exit_s']:.1f} s (depth), {e['pitch_exit_s']:.1f} s (pitch); worst SOE "
              f"margin {e['worst_soe_margin_m']} m, worst pitch margin "
              f"{e['worst_pitch_margin_deg']}°. Orders inside the SOE less the EPS margins: "
              f"{t['orders']['inside']}, judged (held long enough, no casualty, normal mode): "
              f"{t['orders']['judged']}; worst shortfall {t['orders']['worst_shortfall']}.",
              f"Failing runs: {t['failing_runs']}. Failsafe entries "
              f"{t['counters']['failsafe_entries']}, internal errors "
              f"{t['counters']['internal_errors']}, ticks "
              f"{t['counters']['ticks']:,}. Median rms plane rates (deg/s): "
              + ", ".join(f"{k.split('_rms')[0]} {v:.2f}" for k, v in
                          t["activity_median_dps"].items() if v is not None) + ".",
              "", "## Casualties", "",
              "| casualty | runs | must detect | detected | missed | late | misidentified | "
              "allowed delay s | delay median / max s | inside SOE at onset | failed recovery |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, b in t["by_casualty"].items():
        med = "—" if b["delay_median_s"] is None else f"{b['delay_median_s']:.2f}"
        mx = "—" if b["delay_max_s"] is None else f"{b['delay_max_s']:.2f}"
        lo, hi = b["allowed_delay_s"], b.get("allowed_delay_max_s", b["allowed_delay_s"])
        allowed = f"{lo:g}" if hi <= lo else f"{lo:g}–{hi:.3g} (by water)"
        lines.append(f"| {k} | {b['runs']} | {b['must_detect']} | {b['detected']} | "
                     f"{b['missed']} | {b['late']} | {b['misidentified']} | "
                     f"{allowed} | {med} / {mx} | {b['inside_soe_at_onset']} | "
                     f"{b['failed_recovery']} |")
    lines += ["", "## Failing runs", "",
              "Each is a scenario file: `subeps campaign --replay FILE` flies and judges it "
              "again, `subeps sil --scenario FILE [--link mavlink|can]` flies it.", "",
              "| run | failures | file |", "|---|---|---|"]
    for f in doc["failures"][:200]:
        lines.append(f"| {f['index']} | {', '.join(f['failures'])} | `{f['file']}` |")
    if len(doc["failures"]) > 200:
        lines.append(f"| … | {len(doc['failures']) - 200} more in campaign.json | |")
    if wall:
        lines += ["", f"Flown in {wall['wall_s']:.1f} s ({wall['executor']}); "
                  f"{wall.get('us_per_tick', math.nan):.1f} µs per closed-loop tick per core, "
                  f"verdicts {wall.get('judge_us_per_tick', math.nan):.2f} µs per tick "
                  "(campaign_run.json)."]
    lines += ["", "Verdict definitions: `tools/campaign/verdict.py`; plots: `campaign_soe.png`, "
              "`campaign_hist.png`.", ""]
    return "\n".join(lines)


def write(doc: dict, out: Path, wall: dict | None = None) -> dict[str, Path]:
    paths = {"json": out / "campaign.json", "md": out / "campaign.md"}
    paths["json"].write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    paths["md"].write_text(markdown(doc, wall))
    if wall is not None:
        paths["run"] = out / "campaign_run.json"
        paths["run"].write_text(json.dumps(wall, indent=1) + "\n")
    return paths
