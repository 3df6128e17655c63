"""The rows of RELIABILITY.md that tests prove, declared on the tests themselves (a pytest plugin).

A test that belongs in the reliability matrix carries the marker ::

    @pytest.mark.reliability(area="Decoders", row="MAVLink: random bytes never raise",
                             expected="no exception; the next valid frame decodes")

(``pytestmark = pytest.mark.reliability(...)`` for a whole module; a test may carry several).
Tests in folders whose owners keep markers out are named once in ``tests/conftest.py``
(:func:`mark_elsewhere`); a name there that matches no test is an error, as is a marker with an
unknown area or an empty text. So a renamed test cannot silently become "not run".

``python -m pytest --reliability-json FILE`` runs only the marked tests and writes FILE: every
row with its tests' outcomes and durations, and the modules that failed to collect (whose rows
cannot be read); ``--collect-only`` with it checks the declarations without running anything.
:mod:`subeps.tools.reliability` turns the file into the report's table.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

AREAS = ("Decoders", "Values", "Links", "Processes", "Start-up", "Security", "Interoperability",
         "Determinism", "Soak", "Regression", "Casualty")
"""The report's sections, in its order."""
MARKER = "reliability"


class _State:
    """This session's declarations and results (reset by each pytest_configure)."""

    def __init__(self) -> None:
        self.unmatched: dict[str, list] = {}        # mark_elsewhere names matching nothing
        self.collect_errors: dict[str, str] = {}    # module → its error's last line
        self.results: dict[str, dict] = {}          # node id → outcome, duration, reason
        self.items: list = []
        self.declared = False                       # the declarations checked out


_state = _State()


def pytest_addoption(parser) -> None:
    parser.addoption("--reliability-json", default=None, metavar="FILE",
                     help="run only the tests marked reliability(...) and write their rows "
                          "and outcomes to FILE (python -m subeps.tools.reliability)")


def pytest_configure(config) -> None:
    global _state
    config.addinivalue_line("markers", f"{MARKER}(area, row, expected): a row of "
                            "RELIABILITY.md proven by this test (tools/reliability_rows.py)")
    _state = _State()


def mark_elsewhere(items, rows: dict[str, list[tuple[str, str, str]]]) -> None:
    """Give the tests named in ``rows`` (node id, or a module path for all its tests) their
    reliability markers; a name that matches nothing is an error in a --reliability-json run
    (unless its module failed to collect: that is reported as such)."""
    for name, marks in rows.items():
        mine = [i for i in items if i.nodeid == name or i.nodeid.split("[")[0] == name
                or i.nodeid.startswith(name + "::")]
        if not mine:
            _state.unmatched[name] = marks
        for item in mine:
            for area, row, expected in marks:
                item.add_marker(pytest.mark.reliability(area=area, row=row, expected=expected))


def pytest_collectreport(report) -> None:
    if report.failed:
        lines = str(report.longrepr).strip().splitlines()
        _state.collect_errors[report.nodeid] = (lines[-1] if lines else "error")[:300]


def rows_of(item) -> list[dict]:
    """The reliability rows an item declares; ValueError for a malformed declaration."""
    out = []
    for m in item.iter_markers(MARKER):
        kw = dict(m.kwargs)
        if m.args or set(kw) != {"area", "row", "expected"}:
            raise ValueError(f"{item.nodeid}: {MARKER}(...) takes area=, row=, expected= "
                             f"(got args {m.args!r}, keys {sorted(kw)})")
        if kw["area"] not in AREAS:
            raise ValueError(f"{item.nodeid}: area {kw['area']!r}: expected one of "
                             f"{', '.join(AREAS)}")
        if not (isinstance(kw["row"], str) and kw["row"].strip()
                and isinstance(kw["expected"], str) and kw["expected"].strip()):
            raise ValueError(f"{item.nodeid}: row and expected must be non-empty texts")
        out.append(kw)
    return out


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(session, config, items) -> None:
    problems = []
    keep, drop = [], []
    for item in items:                           # declarations are checked in every run
        try:
            (keep if rows_of(item) else drop).append(item)
        except ValueError as e:
            problems.append(str(e))
    if config.getoption("--reliability-json") is None:
        if problems:
            raise pytest.UsageError("reliability rows: " + "; ".join(problems))
        return
    for name in _state.unmatched:
        module = name.split("::")[0]
        if module in _state.collect_errors:
            continue                             # its rows are reported with the error
        why = "no such test (renamed or removed?)" if (config.rootpath / module).exists() \
            else "no such test file"
        problems.append(f"{name}: {why}")
    if problems:
        raise pytest.UsageError("reliability rows: " + "; ".join(problems))
    if drop:
        config.hook.pytest_deselected(items=drop)
    items[:] = keep
    _state.items = keep
    _state.declared = True
    _state.results = {i.nodeid: {"outcome": None, "duration_s": 0.0, "reason": ""}
                      for i in keep}


def pytest_runtest_logreport(report) -> None:
    res = _state.results.get(report.nodeid)
    if res is None:
        return
    res["duration_s"] += report.duration
    if hasattr(report, "wasxfail"):
        res["outcome"] = "xfail" if report.skipped else "xpass"
        res["reason"] = report.wasxfail
    elif report.failed:
        res["outcome"] = "failed"
    elif report.skipped:
        res["outcome"] = "skipped"
        res["reason"] = str(report.longrepr[-1]) if isinstance(report.longrepr, tuple) else ""
    elif report.when == "call" and res["outcome"] is None:
        res["outcome"] = "passed"


def pytest_sessionfinish(session) -> None:
    path = session.config.getoption("--reliability-json")
    if path is None or not _state.declared:
        return
    rows: dict[tuple[str, str], dict] = {}
    for item in _state.items:
        for r in rows_of(item):
            row = rows.setdefault((r["area"], r["row"]), {**r, "tests": []})
            row["tests"].append({"nodeid": item.nodeid, **_state.results[item.nodeid]})
    for name, marks in _state.unmatched.items():  # in a module that did not collect
        error = _state.collect_errors.get(name.split("::")[0])
        for area, row, expected in marks:
            rows.setdefault((area, row), {"area": area, "row": row, "expected": expected,
                                          "tests": []})["tests"].append(
                {"nodeid": name, "outcome": "error", "duration_s": 0.0,
                 "reason": f"not collected: {error}"})
    ordered = sorted(rows.values(), key=lambda r: AREAS.index(r["area"]))   # stable
    Path(path).write_text(json.dumps({"rows": ordered,
                                      "collection_errors": _state.collect_errors},
                                     indent=2) + "\n")
