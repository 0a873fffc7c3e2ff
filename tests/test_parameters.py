"""Parameters: the study's defaults (§4), derived k and c, TOML loading, immutability."""
import dataclasses
from pathlib import Path

import pytest

from stickslip.models.bitrock import NoTorqueLaw, TanhRationalLaw, ViscousLaw
from stickslip.models.parameters import DrillString, Parameters
from stickslip.validation import ConfigError, InputError

STUDY_TOML = Path(__file__).resolve().parents[1] / "src" / "stickslip" / "data" / "study.toml"


def test_defaults_are_the_spec_table():
    s = Parameters().string
    assert s.inertia_bit == 383.0
    assert s.inertia_top == 9.58
    assert s.stiffness == pytest.approx(383.0 * 0.85 ** 2, rel=1e-15)   # 276.72 N·m/rad
    assert s.damping == pytest.approx(2 * 0.25 * 0.85 * 383.0, rel=1e-15)  # 162.78 N·m·s/rad
    assert s.stiffness == pytest.approx(276.72, abs=5e-3)
    assert s.damping == pytest.approx(162.78, abs=5e-3)
    law = Parameters().bit_rock
    assert isinstance(law, TanhRationalLaw)
    assert (law.b0, law.b1, law.b2, law.b3, law.wob_calibration) == (5671.0, 0.4775, 8.7854, 4.5595, 245.0)


def test_from_modal_derives_k_and_c_and_round_trips():
    s = DrillString.from_modal(inertia_bit=200.0, inertia_top=5.0, natural_frequency=1.3,
                               damping_ratio=0.1)
    assert s.stiffness == pytest.approx(200.0 * 1.3 ** 2, rel=1e-15)
    assert s.damping == pytest.approx(2 * 0.1 * 1.3 * 200.0, rel=1e-15)
    assert s.natural_frequency == pytest.approx(1.3, rel=1e-14)
    assert s.damping_ratio == pytest.approx(0.1, rel=1e-14)


def test_zero_damping_ratio_is_allowed_zero_stiffness_is_not():
    assert DrillString.from_modal(damping_ratio=0.0).damping == 0.0
    with pytest.raises(InputError, match="stiffness"):
        DrillString(stiffness=0.0)
    with pytest.raises(InputError, match="inertia_bit"):
        DrillString(inertia_bit=-1.0)
    with pytest.raises(InputError, match="natural_frequency"):
        DrillString.from_modal(natural_frequency=float("nan"))


def test_parameters_are_immutable():
    p = Parameters()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.string.stiffness = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.bit_rock.b0 = 1.0
    q = p.with_string(inertia_top=20.0)
    assert q.string.inertia_top == 20.0 and p.string.inertia_top == 9.58


def test_study_toml_equals_the_defaults():
    assert Parameters.from_toml(STUDY_TOML) == Parameters()


def test_toml_with_stiffness_and_damping_given_directly(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[string]\nstiffness = 300.0\ndamping = 100.0\n[bit_rock]\nb0 = 6000.0\n")
    p = Parameters.from_toml(f)
    assert p.string.stiffness == 300.0 and p.string.damping == 100.0
    assert p.bit_rock.b0 == 6000.0 and p.bit_rock.b1 == 0.4775


def test_toml_modal_values_derive_k_and_c(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[string]\ninertia_bit = 100.0\nnatural_frequency = 2.0\ndamping_ratio = 0.5\n")
    s = Parameters.from_toml(f).string
    assert s.stiffness == pytest.approx(400.0) and s.damping == pytest.approx(200.0)


def test_other_laws_load_by_name(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('[bit_rock]\nlaw = "viscous"\ncb = 250.0\n')
    assert Parameters.from_toml(f).bit_rock == ViscousLaw(cb=250.0)
    f.write_text('[bit_rock]\nlaw = "none"\n')
    assert isinstance(Parameters.from_toml(f).bit_rock, NoTorqueLaw)


def test_dict_round_trip():
    for law in (TanhRationalLaw(b0=1.0), ViscousLaw(cb=3.0), NoTorqueLaw()):
        p = Parameters(DrillString(inertia_bit=10.0, inertia_top=2.0, stiffness=3.0, damping=0.5), law)
        assert Parameters.from_dict(p.to_dict()) == p


@pytest.mark.parametrize("text, word", [
    ("[string]\nlength = 5000.0\n", "length"),
    ("[pipe]\nx = 1\n", "pipe"),
    ("[bit_rock]\nb9 = 1.0\n", "b9"),
    ("[string]\nnatural_frequency = 1.0\nstiffness = 2.0\n", "not both"),
    ("[string]\ndamping_ratio = 0.1\ndamping = 2.0\n", "not both"),
    ("[string]\ninertia_bit = -3.0\n", "inertia_bit"),
    ("[string]\ninertia_bit = 'heavy'\n", "inertia_bit"),
    ("[bit_rock]\nlaw = 'magic'\n", "bit_rock.law"),
    ("[string\n", "not valid TOML"),
])
def test_bad_config_is_rejected_by_name(tmp_path, text, word):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=word):
        Parameters.from_toml(f)


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        Parameters.from_toml(tmp_path / "nope.toml")
