"""The bundled EPS scenarios (in-process link, fast): with the EPS the boat stays inside the SOE,
without it the same order takes it out. A firmware asked for its EPS either has it or does not
start (tests/sil/test_eps_required.py), so nothing here is skipped."""

from __future__ import annotations

import pytest

from subeps.hil.scenario import load_scenario
from subeps.hil.sil import run_sil
from subeps.tools.campaign.envelope import load_envelope


def test_depth_change_with_and_without_eps(tmp_path) -> None:
    on = run_sil(load_scenario("depth_change_eps").with_link("inproc"), tmp_path / "on",
                 make_plot=False)
    off = run_sil(load_scenario("depth_change_no_eps").with_link("inproc"), tmp_path / "off",
                  make_plot=False)
    assert on["eps"].startswith("EPS on") and on["soe"].startswith("SOE")
    assert on["soe_exits"] == [] and on["min_soe_margin_m"] > 0 and on["eps_interventions"] > 0
    # without it the boat runs at 18 kn at 250 m, where the boundary is ~50 m
    assert off["soe_exits"] and off["min_soe_margin_m"] < -150 and off["max_speed_kn"] > 17.5
    # with it the speed stays below the table's cliff (the deep boundary falls from 219 m at
    # 14 kn to 47 m at 15 kn) and the boat goes as deep as the table allows there, less the
    # EPS's 6 m margin: protected, not over-restricted
    eo = on["eps_orders"]                # what the operator asked and what the EPS let through
    assert on["max_speed_kn"] < 14.5
    z_max = float(load_envelope("suboff70").z_max(eo["max_speed_after_eps_kn"]))
    assert z_max - 15.0 < on["max_depth_m"] < z_max
    assert eo["max_speed_order_kn"] == pytest.approx(18.0)
    assert eo["max_speed_after_eps_kn"] < 14.5 and eo["max_depth_after_eps_m"] < 220.0
    assert off["eps_orders"] == {}


def test_overspeed_at_depth_is_limited(tmp_path) -> None:
    s = run_sil(load_scenario("overspeed_at_depth").with_link("inproc"), tmp_path,
                make_plot=False)
    assert s["soe_exits"] == [] and s["max_speed_kn"] < 14.5 and s["eps_interventions"] > 0
    assert s["eps_orders"]["max_speed_order_kn"] == pytest.approx(20.0)
    assert s["max_speed_kn"] > 12.5                       # held below the cliff, not far below
