"""The EPS's data files into its parameter record: :func:`load_params` (Python, at start-up).

From ``firmware_py/data/``: ``eps_<vehicle>.toml`` (limits, margins, solver, online network,
per-channel estimator and limiter settings, override timing; one table per block, keys as the
fields of its record), ``eps_model_<vehicle>.json`` (the linear models against speed, made by
``tools/linear_model.py``), the quantised prior networks ``nn_<vehicle>_<channel>.json`` (made
by ``tools/train_nn.py``, checksums verified) and the SOE table ``soe/<vehicle>.json`` (made by
``subeps soe``, read by :func:`load_soe_table`). Anything missing or malformed raises an error
that names the file and the key: the firmware does not start without its EPS.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np

from subeps.firmware_py import dynamic_trim, estimator, limiter, model_error, network, override
from subeps.firmware_py.eps import CHANNELS, MAX_SOE_ROWS, PARAMS
from subeps.firmware_py.quantised import QuantisedNetwork
from subeps.firmware_py.record import ParameterError, fill
from subeps.firmware_py.signals import KNOT_MPS, SoeBoundary
from subeps.firmware_py.soe_table import SoeTableError
from subeps.firmware_py.soe_table import load_soe_table as _soe_table
from subeps.firmware_py.weights import WeightsFileError, load_weights

DATA_DIR = Path(__file__).with_name("data")
SOE_PROVENANCE = ("soe_table_id", "soe_boundary", "soe_samples")
"""The EPS parameters (and status fields) that name the SOE table: set from the table."""


def load_soe_table(vehicle: str = "suboff70", path: str | Path | None = None,
                   boundary: str = "robust") -> dict:
    """The SOE table built by ``subeps soe``, through the one loader
    (:mod:`subeps.firmware_py.soe_table`; the robust boundary by default): speed_kn, z_max_m
    (no safe depth → −1) and z_min_m (→ 0) lists, the path read, the boundary, the table's
    provenance (reported with the EPS's limits), its file's sha256 and its wire id
    (``table_id``: the sha256's first 4 bytes, big-endian)."""
    t = _soe_table(vehicle, path, boundary)
    return {"path": t.path, "speed_kn": list(t.speed_kn),
            "z_max_m": [z if ok else -1.0 for z, ok in zip(t.z_max_m, t.safe, strict=True)],
            "z_min_m": [z if ok else 0.0 for z, ok in zip(t.z_min_m, t.safe, strict=True)],
            "boundary": t.boundary, "provenance": t.provenance, "sha256": t.sha256,
            "table_id": t.table_id}


def _table(doc: dict, key: str, file: str, keys: set[str] | None = None) -> dict:
    t = doc.get(key)
    if not isinstance(t, dict):
        raise ParameterError(f"{file}: missing table [{key}]")
    if keys is not None and set(t) != keys:
        raise ParameterError(f"{file}: [{key}]: unknown keys {sorted(set(t) - keys)}, "
                             f"missing keys {sorted(keys - set(t))}")
    return t


def _integer(v, file: str, key: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ParameterError(f"{file}: {key} = {v!r}: expected an integer in [{lo}, {hi}]")
    return v


def _row(v, n: int, file: str, key: str, increasing: bool = False) -> np.ndarray:
    """``n`` finite numbers (strictly increasing if asked)."""
    try:
        a = np.array(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{file}: {key}: expected {n} numbers ({exc})") from exc
    if a.shape != (n,) or not np.all(np.isfinite(a)) or any(isinstance(x, bool) for x in v):
        raise ParameterError(f"{file}: {key}: expected {n} finite numbers, got {v!r}")
    if increasing and np.any(np.diff(a) <= 0.0):
        raise ParameterError(f"{file}: {key}: must increase strictly, got {v!r}")
    return a


def _load_soe(p, vehicle: str, path, boundary: str = "robust") -> dict:
    try:
        soe = load_soe_table(vehicle, path, boundary)
        file = soe["path"]
        n = len(soe["speed_kn"])
    except (OSError, json.JSONDecodeError, KeyError, TypeError, SoeTableError) as exc:
        raise ParameterError(f"SOE table of {vehicle} ({path or 'default'}): cannot read: "
                             f"{exc!r}") from exc
    if not 1 <= n <= MAX_SOE_ROWS:
        raise ParameterError(f"{file}: speed_kn: 1 to {MAX_SOE_ROWS} rows, got {n}")
    p["n_soe"] = n
    p["soe_speed_mps"][:n] = _row(soe["speed_kn"], n, file, "speed_kn", True) * KNOT_MPS
    p["soe_z_max_m"][:n] = _row(soe["z_max_m"], n, file, "z_max_m")
    p["soe_z_min_m"][:n] = _row(soe["z_min_m"], n, file, "z_min_m")
    p["soe_table_id"] = soe["table_id"]
    p["soe_boundary"] = SoeBoundary[soe["boundary"].upper()]
    p["soe_samples"] = soe["provenance"].samples if soe["boundary"] == "robust" else 0
    return soe


def _load_model(pe, model: dict, channel: str, file: str) -> None:
    try:
        speeds = model["speed_kn"]
        rows = model[channel]
        n = len(speeds)
        cols = {k: [r[k] for r in rows] for k in ("a0", "a1", "b0", "c0")}
    except (KeyError, TypeError) as exc:
        raise ParameterError(f"{file}: {channel}: missing or malformed {exc!r}") from exc
    if not 1 <= n <= estimator.MAX_ROWS or len(rows) != n:
        raise ParameterError(f"{file}: {channel}: need one row per speed_kn entry "
                             f"(1 to {estimator.MAX_ROWS}), got {len(rows)} for {n}")
    pe["n_rows"] = n
    pe["speed_mps"][:n] = _row(speeds, n, file, "speed_kn", True) * KNOT_MPS
    for k, v in cols.items():
        pe[k][:n] = _row(v, n, file, f"{channel}.{k}")


def load_params(p, vehicle: str = "suboff70", dt: float = 0.05, *,
                soe_path: str | Path | None = None, config_path: str | Path | None = None,
                prior: bool | None = None, learn: bool = True,
                soe_boundary: str = "robust") -> dict:
    """Fill the EPS parameter record view ``p`` (or its 1-element array) for ``vehicle``.

    From ``eps_<vehicle>.toml`` (or ``config_path``), ``eps_model_<vehicle>.json``, the prior
    weights files ``nn_<vehicle>_<channel>.json`` (checksums verified) and the SOE table (or
    ``soe_path``). ``prior``: use the quantised priors Δ̂₀ (None: the file's ``nn_prior``);
    ``learn``: the online parts Δ̂₁ learn; ``soe_boundary``: the table's robust (default) or
    nominal boundary. Returns the SOE table read (with its provenance). Anything missing or
    malformed raises
    :class:`~record.ParameterError` (or :class:`~weights.WeightsFileError`) naming the file
    and the key: the firmware does not start without its EPS.
    """
    if isinstance(p, np.ndarray):
        p = p[0]
    cfg_path = Path(config_path) if config_path else DATA_DIR / f"eps_{vehicle}.toml"
    file = str(cfg_path)
    try:
        cfg = tomllib.loads(cfg_path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ParameterError(f"{file}: cannot read: {exc}") from exc
    top = {"source", "nn_prior", "limits", "solver", "online_network", "override", *CHANNELS}
    if set(cfg) != top:
        raise ParameterError(f"{file}: unknown keys {sorted(set(cfg) - top)}, "
                             f"missing keys {sorted(top - set(cfg))}")
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ParameterError(f"eps: dt = {dt!r}: must be a positive number of seconds")
    PARAMS.initialise(p)
    p["dt_s"] = dt
    fill(PARAMS, p, _table(cfg, "limits", file), file, "limits.",
         skip=("dt_s", "n_soe", *SOE_PROVENANCE))
    if not 0.0 <= p["pitch_margin_rad"] < p["pitch_max_rad"] <= p["pitch_cmd_range_rad"]:
        raise ParameterError(f"{file}: limits: need 0 ≤ pitch_margin_rad < pitch_max_rad ≤ "
                             "pitch_cmd_range_rad")
    if not p["hard_depth_min_m"] < p["hard_depth_max_m"]:
        raise ParameterError(f"{file}: limits: need hard_depth_min_m < hard_depth_max_m")
    use_prior = cfg["nn_prior"] if prior is None else prior
    if not isinstance(use_prior, bool):
        raise ParameterError(f"{file}: nn_prior = {use_prior!r}: expected true or false")

    solver = dict(_table(cfg, "solver", file, {"max_iterations", "min_relaxation", "patience"}))
    _integer(solver["max_iterations"], file, "solver.max_iterations", 1, 1000)
    _integer(solver["patience"], file, "solver.patience", 1, 1000)
    keys = {"hidden", "gamma_w", "gamma_v", "kappa", "w_max", "v_max", "bias_v", "bias_w",
            "init_scale", "taylor_term", "seed"}
    nn = _table(cfg, "online_network", file, keys)
    hidden = _integer(nn["hidden"], file, "online_network.hidden", 1, network.MAX_HIDDEN)
    seed = _integer(nn["seed"], file, "online_network.seed", 0, 2**63 - 1)
    if not isinstance(nn["taylor_term"], bool):
        raise ParameterError(f"{file}: online_network.taylor_term: expected true or false")
    for k in keys - {"hidden", "seed", "taylor_term"}:
        v = nn[k]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ParameterError(f"{file}: online_network.{k} = {v!r}: expected a number")

    model_file = DATA_DIR / f"eps_model_{vehicle}.json"
    try:
        model = json.loads(model_file.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ParameterError(f"{model_file}: cannot read: {exc}") from exc

    ranges = {"depth": (0.0, float(p["depth_order_max_m"])),
              "pitch": (-float(p["pitch_cmd_range_rad"]), float(p["pitch_cmd_range_rad"])),
              "speed": (0.0, float(p["speed_order_max_mps"]))}
    channel_keys = {"gain_y", "gain_rate", "rate_weight", "online_limit", "online_trim_limit",
                    "prior_limit",
                    "tolerance", "input_offset", "input_scale", "limiter"}
    for ch in CHANNELS:
        t = _table(cfg, ch, file, channel_keys)
        pe = p[ch]
        fill(estimator.PARAMS, pe, {k: t[k] for k in ("gain_y", "gain_rate", "rate_weight")},
             file, f"{ch}.", skip=("relative_degree", "delta_limit", "learn", "n_rows"))
        pe["relative_degree"] = 1 if ch == "speed" else 2
        pe["learn"] = bool(learn)
        _load_model(pe, model, ch, str(model_file))
        pm = pe["model"]
        fill(model_error.PARAMS, pm, {k: t[k] for k in ("prior_limit", "online_limit",
                                                        "online_trim_limit")},
             file, f"{ch}.", skip=("has_prior", "has_online"))
        pe["delta_limit"] = pm["prior_limit"] + pm["online_limit"]
        u_min, u_max = ranges[ch]
        fill(dynamic_trim.PARAMS, pe["solver"],
             {**solver, "tolerance": t["tolerance"]}, file, f"{ch}.", skip=("u_min", "u_max"))
        pe["solver"]["u_min"], pe["solver"]["u_max"] = u_min, u_max
        try:
            network.configure(
                pm["online"], 4, hidden, input_offset=_row(t["input_offset"], 4, file,
                                                           f"{ch}.input_offset"),
                input_scale=_row(t["input_scale"], 4, file, f"{ch}.input_scale"),
                bias_v=nn["bias_v"], bias_w=nn["bias_w"], gamma_w=nn["gamma_w"],
                gamma_v=nn["gamma_v"], kappa=nn["kappa"], w_max=nn["w_max"], v_max=nn["v_max"],
                taylor_term=nn["taylor_term"], seed=seed, init_scale=nn["init_scale"])
        except ValueError as exc:
            raise ParameterError(f"{file}: [online_network] / [{ch}]: {exc}") from exc
        pm["has_online"] = True
        pm["has_prior"] = use_prior
        if use_prior:
            path = DATA_DIR / f"nn_{vehicle}_{ch}.json"
            q = load_weights(path)
            if not isinstance(q, QuantisedNetwork):
                raise WeightsFileError(f"{path}: the firmware's prior must be a quantised network")
            if q.n_inputs != len(model_error.INPUTS):
                raise WeightsFileError(f"{path}: the prior needs inputs "
                                       f"{model_error.INPUTS}, it has {q.n_inputs}")
            pm["prior"] = q.p
        pl = p[f"{ch}_limiter"]
        fill(limiter.PARAMS, pl, _table(t, "limiter", f"{file}: [{ch}]"), file, f"{ch}.limiter.",
             skip=("u_min", "u_max"))
        pl["u_min"], pl["u_max"] = u_min, u_max
    fill(override.PARAMS, p["override"], _table(cfg, "override", file), file, "override.")
    override.check(p["override"], file)
    return _load_soe(p, vehicle, soe_path, soe_boundary)
