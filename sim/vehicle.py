"""Vehicle front end: load a vehicle file, name its vectors, evaluate and integrate its model.

A vehicle file (TOML) names a ``model`` family; each family is a module in ``sim.models`` that
provides ``SCHEMA``, ``state_names(values)``, ``input_names(values)``, ``build_params(values)``,
a compiled ``derivative_kernel(x, u, p, out, scratch)`` and optionally ``check_input(p, x, u)``
(raises ValueError where the model has no real value). This front end is the same for every
family, the way one ``AP_Baro`` front end serves many sensor back ends.
"""

from __future__ import annotations

import hashlib
import importlib
import tomllib
from functools import cached_property
from pathlib import Path
from types import ModuleType

import numpy as np

from subeps.sim.integrate import SCRATCH, Integrator, make_integrator, work_array
from subeps.sim.schema import SchemaError, validate_tree

VEHICLE_DIR = Path(__file__).with_name("vehicles")

MODEL_FAMILIES = {
    "npsauv": "subeps.sim.models.npsauv",
    "submarine": "subeps.sim.models.submarine",
}

_INTEGRATORS: dict[str, Integrator] = {}


def available_vehicles() -> list[str]:
    """Names of the vehicle files shipped with subeps."""
    return sorted(p.stem for p in VEHICLE_DIR.glob("*.toml"))


def vehicle_path(name_or_path: str | Path) -> Path:
    """Resolve a shipped vehicle name or a path to a vehicle file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise SchemaError(f"{p}: no such vehicle file")
        return p
    shipped = VEHICLE_DIR / f"{name_or_path}.toml"
    if not shipped.exists():
        raise SchemaError(f"unknown vehicle {str(name_or_path)!r}; shipped vehicles: "
                          f"{', '.join(available_vehicles())} (or give a path to a .toml file)")
    return shipped


class Vehicle:
    """A loaded, validated vehicle with its model.

    ``state_names`` / ``input_names`` give the documented order of the state and input vectors.
    ``derivative(x, u)`` returns ẋ; ``step(x, u, dt, n)`` advances by n RK4 steps of dt seconds;
    ``step_batch(X, U, dt, n)`` advances N scenarios at once (arrays of shape (N, n_state) and
    (N, n_input)).
    """

    def __init__(self, path: Path, model: ModuleType, values: dict, sources: dict):
        self.path = Path(path)
        self.model = model
        self.values = values
        self.sources = sources
        self.name: str = values["name"]
        self.state_names: tuple[str, ...] = tuple(model.state_names(values))
        self.input_names: tuple[str, ...] = tuple(model.input_names(values))
        self.params = model.build_params(values)
        self.sha256 = hashlib.sha256(self.path.read_bytes()).hexdigest()
        self._work = work_array(self.n_state)
        self._out = np.empty(self.n_state)

    def __repr__(self) -> str:
        return f"Vehicle({self.name!r}, model={self.values['model']!r}, path={str(self.path)!r})"

    @property
    def n_state(self) -> int:
        return len(self.state_names)

    @property
    def n_input(self) -> int:
        return len(self.input_names)

    @cached_property
    def state_index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.state_names)}

    @cached_property
    def input_index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.input_names)}

    @property
    def integrator(self) -> Integrator:
        key = self.model.__name__
        if key not in _INTEGRATORS:
            _INTEGRATORS[key] = make_integrator(self.model.derivative_kernel)
        return _INTEGRATORS[key]

    def _check(self, x: np.ndarray, u: np.ndarray, batch: bool) -> tuple[np.ndarray, np.ndarray]:
        x = np.ascontiguousarray(x, dtype=np.float64)
        u = np.ascontiguousarray(u, dtype=np.float64)
        nd = 2 if batch else 1
        if x.ndim != nd or x.shape[-1] != self.n_state:
            raise ValueError(f"{self.name}: state must have shape {'(N, ' if batch else '('}"
                             f"{self.n_state}), got {x.shape}")
        if u.ndim != nd or u.shape[-1] != self.n_input:
            raise ValueError(f"{self.name}: input must have shape {'(N, ' if batch else '('}"
                             f"{self.n_input}), got {u.shape}")
        if batch and x.shape[0] != u.shape[0]:
            raise ValueError(f"{self.name}: {x.shape[0]} states but {u.shape[0]} inputs")
        return x, u

    def derivative(self, x, u) -> np.ndarray:
        """ẋ = f(x, u) for one state and input vector (documented order)."""
        x, u = self._check(x, u, batch=False)
        check = getattr(self.model, "check_input", None)
        if check is not None:
            check(self.params, x, u)
        out = np.empty(self.n_state)
        self.model.derivative_kernel(x, u, self.params, out, np.empty(SCRATCH))
        return out

    def step(self, x, u, dt: float, n: int = 1) -> np.ndarray:
        """Return the state after ``n`` RK4 steps of ``dt`` s with input ``u`` held."""
        x, u = self._check(x, u, batch=False)
        x = x.copy()
        self.integrator.steps(x, u, self.params, float(dt), int(n), self._work)
        return x

    def step_inplace(self, x: np.ndarray, u: np.ndarray, dt: float, n: int = 1) -> None:
        """Advance the contiguous float64 array ``x`` in place (no checks, no allocation)."""
        self.integrator.steps(x, u, self.params, dt, n, self._work)

    def step_batch(self, X, U, dt: float, n: int = 1) -> np.ndarray:
        """Return the N states after ``n`` RK4 steps, each row with its own input row."""
        X, U = self._check(X, U, batch=True)
        X = X.copy()
        self.integrator.batch(X, U, self.params, float(dt), int(n))
        return X

    def step_batch_inplace(self, X: np.ndarray, U: np.ndarray, dt: float, n: int = 1) -> None:
        """Advance the C-contiguous (N, n_state) array ``X`` in place."""
        self.integrator.batch(X, U, self.params, dt, n)

    def step_batch_track(self, X: np.ndarray, U: np.ndarray, dt: float, n: int, t0: float,
                         a: str, b: str, ext: np.ndarray) -> None:
        """Advance X in place by n steps, updating per-row extrema of states ``a`` and ``b``.

        ``ext`` (N, 6) holds max a, time of max a, min a, time of min a, max b, min b; start it
        with :func:`new_extrema`. Used by the SOE sweeps to record peak depth and pitch.
        """
        idx = np.array([self.state_index[a], self.state_index[b]], dtype=np.int64)
        self.integrator.batch_track(X, U, self.params, float(dt), int(n), float(t0), idx, ext)

    def zero_state(self) -> np.ndarray:
        return np.zeros(self.n_state)

    def zero_input(self) -> np.ndarray:
        return np.zeros(self.n_input)


def new_extrema(n: int) -> np.ndarray:
    """An (n, 6) extrema table ready for :meth:`Vehicle.step_batch_track`."""
    ext = np.empty((n, 6))
    ext[:, [0, 4]] = -np.inf
    ext[:, [2, 5]] = np.inf
    ext[:, [1, 3]] = np.nan
    return ext


def load_vehicle(name_or_path: str | Path) -> Vehicle:
    """Load a shipped vehicle by name (``suboff70``, ``npsauv2``) or a vehicle file by path."""
    path = vehicle_path(name_or_path)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise SchemaError(f"{path}: not valid TOML: {e}") from None
    family = raw.get("model")
    if family not in MODEL_FAMILIES:
        raise SchemaError(f"{path}: key 'model' must be one of {sorted(MODEL_FAMILIES)}, "
                          f"got {family!r}")
    module = importlib.import_module(MODEL_FAMILIES[family])
    values, sources = validate_tree(raw, module.SCHEMA, str(path), need_sources=True)
    return Vehicle(path, module, values, sources)
