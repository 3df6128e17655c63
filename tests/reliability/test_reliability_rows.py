"""The reliability report's rows come from the tests (tools/reliability_rows.py): every declared
row names a collected test, a name that matches no test is an error (not "not run"), a
malformed declaration fails every run, and the outcomes reach the rows file."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def pytest_in(folder: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           *args], cwd=folder, capture_output=True, text=True, timeout=300)


def project(tmp_path: Path, tests: str, elsewhere: str = "{}") -> Path:
    """A small test project using the plugin, with ``ELSEWHERE`` rows in its conftest."""
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    (tmp_path / "conftest.py").write_text(textwrap.dedent(f"""\
        pytest_plugins = ("subeps.tools.reliability_rows",)
        ELSEWHERE = {elsewhere}

        def pytest_collection_modifyitems(config, items):
            from subeps.tools.reliability_rows import mark_elsewhere

            mark_elsewhere(items, ELSEWHERE)
        """))
    (tmp_path / "test_rows.py").write_text(textwrap.dedent(tests))
    return tmp_path


MARKED = '''\
    import pytest

    row = pytest.mark.reliability

    @row(area="Links", row="a", expected="passes")
    def test_pass():
        pass

    @row(area="Links", row="a", expected="passes")
    @pytest.mark.parametrize("x", [1, 2])
    def test_pass_too(x):
        pass

    @row(area="Values", row="b", expected="fails")
    def test_fail():
        assert False

    @row(area="Security", row="c", expected="xfails")
    @pytest.mark.xfail(reason="not yet", strict=True)
    def test_xfail():
        assert False

    def test_unmarked():
        pass

    def test_named_elsewhere():
        pass
'''


def test_every_declared_row_names_a_collected_test(tmp_path) -> None:
    """The suite's own declarations, as the tool reads them (collect only)."""
    import importlib.util

    from subeps.tools.reliability_rows import AREAS

    spec = importlib.util.spec_from_file_location("suite_conftest", ROOT / "tests" / "conftest.py")
    suite = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(suite)
    ELSEWHERE = suite.ELSEWHERE  # noqa: N806

    out = tmp_path / "rows.json"
    r = pytest_in(ROOT, "--collect-only", f"--reliability-json={out}",
                  "--continue-on-collection-errors", "tests")
    assert r.returncode != 4 and out.exists(), r.stdout[-2000:] + r.stderr[-2000:]
    data = json.loads(out.read_text())
    rows = data["rows"]
    assert len(rows) >= 40 and {r["area"] for r in rows} == set(AREAS)
    ids = {t["nodeid"] for r in rows for t in r["tests"]}
    for name in ELSEWHERE:                 # collected, or its module's error is reported
        assert any(i == name or i.startswith(name + "::") for i in ids), name
    for r in rows:
        for t in r["tests"]:
            if t["outcome"] == "error":
                assert t["nodeid"].split("::")[0] in data["collection_errors"], t


def test_outcomes_reach_the_rows_file(tmp_path) -> None:
    p = project(tmp_path, MARKED, '{"test_rows.py::test_named_elsewhere": '
                '[("Soak", "d", "named in conftest")]}')
    out = tmp_path / "rows.json"
    r = pytest_in(p, f"--reliability-json={out}")
    assert r.returncode == 1                                 # test_fail failed
    assert "1 deselected" in r.stdout                        # test_unmarked is not a row
    rows = {x["row"]: x for x in json.loads(out.read_text())["rows"]}
    assert list(rows) == ["b", "a", "c", "d"]                # Values, Links, Security, Soak
    assert [t["outcome"] for t in rows["a"]["tests"]] == ["passed"] * 3
    assert rows["b"]["tests"][0]["outcome"] == "failed"
    assert rows["c"]["tests"][0] == {"nodeid": "test_rows.py::test_xfail", "outcome": "xfail",
                                     "duration_s": rows["c"]["tests"][0]["duration_s"],
                                     "reason": "not yet"}
    assert rows["d"]["tests"][0]["outcome"] == "passed" and rows["d"]["area"] == "Soak"


def test_a_name_matching_no_test_is_an_error(tmp_path) -> None:
    p = project(tmp_path, MARKED, '{"test_rows.py::test_renamed": [("Soak", "d", "x")], '
                '"test_gone.py": [("Soak", "e", "y")]}')
    r = pytest_in(p, f"--reliability-json={tmp_path / 'rows.json'}")
    assert r.returncode == 4, r.stdout + r.stderr
    assert "test_rows.py::test_renamed: no such test (renamed or removed?)" in r.stderr
    assert "test_gone.py: no such test file" in r.stderr
    assert not (tmp_path / "rows.json").exists()


def test_a_malformed_declaration_fails_every_run(tmp_path) -> None:
    p = project(tmp_path, '''\
        import pytest

        @pytest.mark.reliability(area="Weather", row="a", expected="b")
        def test_x():
            pass
        ''')
    r = pytest_in(p)                                          # not only the tool's runs
    assert r.returncode == 4 and "area 'Weather': expected one of" in r.stderr, r.stderr


def test_the_tool_refuses_wrong_declarations(tmp_path, monkeypatch) -> None:
    """python -m subeps.tools.reliability stops (rc 2) before any SIL run when the tests'
    declarations are wrong, naming the problem."""
    from subeps.tools import reliability

    def broken(tmp: Path, collect_only: bool = False) -> dict:
        raise reliability.RowsError("tests/x.py::test_y: no such test (renamed or removed?)")

    monkeypatch.setattr(reliability, "run_tests", broken)
    monkeypatch.setattr(reliability, "link_cases", lambda: 1 / 0)   # never reached
    assert reliability.main(["--out", str(tmp_path / "R.md")]) == 2
    assert not (tmp_path / "R.md").exists()
