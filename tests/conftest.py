"""Suite-wide: the reliability rows plugin (tools/reliability_rows.py) and the rows of tests that
carry no marker of their own because their folder is kept free of them (tests/firmware)."""

from __future__ import annotations

pytest_plugins = ("subeps.tools.reliability_rows",)

ELSEWHERE = {
    "tests/firmware/test_failsafe.py::test_nan_and_implausible_values_are_rejected_and_counted": [
        ("Values", "NaN, 50 m depth jump, pitch 90°+ in the sensor vector",
         "rejected, counted by field and reason, last good value held")],
    "tests/firmware/test_failsafe.py::test_stale_frames_enter_and_leave_the_safe_state": [
        ("Values", "stale frames",
         "safe state (planes 0, slow ahead) within the 0.5 s timeout, resume after")],
    "tests/firmware/test_failsafe.py::test_no_input_makes_the_tick_raise": [
        ("Values", "fuzzed vectors (any length, NaN, ±inf, ±1e12)",
         "the tick never raises; commands stay in their limits")],
    "tests/firmware/test_override.py": [
        ("Security", "EPS override procedure: confirm too soon, arm lapse, expiry, renew, "
         "release, bad clock", "rejected, lapses after 10 s, expires after 600 s; a bad clock "
         "never engages")],
    "tests/firmware/test_flooding.py": [
        ("Casualty", "flooding (0.05 m², 4-16 kn, 60-250 m); hard manoeuvres with sensor noise "
         "and a plane-feedback bias", "detected from the heaviness observer within 10 s; "
         "the manoeuvres are not flooding")],
}


def pytest_collection_modifyitems(config, items) -> None:
    from subeps.tools.reliability_rows import mark_elsewhere

    mark_elsewhere(items, ELSEWHERE)
