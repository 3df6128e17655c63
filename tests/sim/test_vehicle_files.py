"""Loading validates vehicle files: errors name the file, the key and what was expected."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from subeps.sim.schema import SchemaError
from subeps.sim.vehicle import VEHICLE_DIR, available_vehicles, load_vehicle

SUBOFF = (VEHICLE_DIR / "suboff70.toml").read_text()


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "boat.toml"
    p.write_text(text)
    return p


def test_shipped_vehicles_load_and_name_their_vectors():
    assert {"suboff70", "npsauv2"} <= set(available_vehicles())
    v = load_vehicle("suboff70")
    assert v.state_names[:3] == ("u_mps", "v_mps", "w_mps")
    assert "hole_area_m2_mid" in v.input_names and "blow_fwd" in v.input_names
    assert len(v.state_names) == len(set(v.state_names)) == v.n_state
    assert load_vehicle(VEHICLE_DIR / "suboff70.toml").sha256 == v.sha256
    assert load_vehicle("npsauv2").n_state == 17


def test_unknown_vehicle_name_lists_the_shipped_ones():
    with pytest.raises(SchemaError, match=r"unknown vehicle 'nautilus'.*suboff70"):
        load_vehicle("nautilus")


def test_unknown_key_is_named(tmp_path):
    p = _write(tmp_path, SUBOFF.replace("BG_m = 0.5", "BG_m = 0.5\nGM_m = 0.4"))
    with pytest.raises(SchemaError, match=re.escape(f"{p}: unknown key mass.'GM_m'")):
        load_vehicle(p)


def test_missing_key_is_named(tmp_path):
    p = _write(tmp_path, SUBOFF.replace("M_w = 0.010324\n", ""))
    with pytest.raises(SchemaError, match=r"boat.toml: missing key hydro.M_w"):
        load_vehicle(p)


def test_mistyped_value_says_what_was_expected(tmp_path):
    p = _write(tmp_path, SUBOFF.replace("BG_m = 0.5", 'BG_m = "half a metre"'))
    with pytest.raises(SchemaError, match=r"mass.BG_m: expected a number \[m\]"):
        load_vehicle(p)


def test_out_of_range_value_is_rejected(tmp_path):
    p = _write(tmp_path, SUBOFF.replace("rho_kgpm3 = 1025.0", "rho_kgpm3 = 10.25"))
    with pytest.raises(SchemaError, match=r"environment.rho_kgpm3: 10.25 is outside"):
        load_vehicle(p)


def test_every_number_needs_a_source(tmp_path):
    text = SUBOFF.replace('[hydro]\nsource = "Roddy 1990 (DTRC/SHD-1298-08), fully appended '
                          'SUBOFF, captive-model tests at 6.5 kn"\n', "[hydro]\n")
    assert text != SUBOFF
    with pytest.raises(SchemaError, match=r"hydro.Z_w has no source"):
        load_vehicle(_write(tmp_path, text))


def test_every_estimate_is_labelled_and_sources_are_kept():
    v = load_vehicle("suboff70")
    assert v.sources["hydro"]["Z_w"].startswith("Roddy 1990")
    assert "estimate" in v.sources["hydro"]["X_udot"]
    assert "estimate" in v.sources["sail_plane"]["Z_db"]


def test_bad_vector_shapes_are_clear_errors():
    v = load_vehicle("suboff70")
    with pytest.raises(ValueError, match=r"state must have shape \(23\)"):
        v.derivative(np.zeros(5), np.zeros(v.n_input))
    with pytest.raises(ValueError, match=r"3 states but 2 inputs"):
        v.step_batch(np.zeros((3, v.n_state)), np.zeros((2, v.n_input)), 0.05)
