"""Controllers declare their parameters (issue 11): the tuner, the bounds checks, the
config's [tuning.bounds] and the CLI's help read the declaration, not names or prefixes."""
from __future__ import annotations

import numpy as np
import pytest

from stickslip import cli
from stickslip.control.controllers import (
    KD, KP, STRATEGIES, Gain, Strategy, check_bounds, get_strategy, parameters)
from stickslip.models.parameters import ConfigError, tuning_from_dict
from stickslip.core.simulation import SimSettings
from stickslip.sweeps.tuning import tune
from stickslip.validation import InputError

SHORT = SimSettings(duration=60.0)

# S1's declaration under other names: nothing in the tuner may depend on the names
TOP = Gain("kTop", KP.unit, KP.bounds, KP.ceiling, "S1's kP renamed", initial=KP.initial)
DAMP = Gain("cTop", KD.unit, KD.bounds, KD.ceiling, "S1's kD renamed", initial=KD.initial)
RENAMED = Strategy("sx", (TOP, DAMP), (("kP1", "kTop"), ("kD1", "cTop")), "none", "top_rms")


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setitem(STRATEGIES, "sx", RENAMED)
    return RENAMED


def test_a_renamed_strategy_tunes_exactly_as_the_original():
    """Same declaration, other names: the same searches, bit for bit."""
    a = tune("s1", 100, 245, settings=SHORT, starts=2)
    b = tune(RENAMED, 100, 245, settings=SHORT, starts=2)
    assert (b.gains["kTop"], b.gains["cTop"]) == (a.gains["kP"], a.gains["kD"])
    assert (b.cost, b.evaluations) == (a.cost, a.evaluations)
    assert b.bounds is None  # the declared bounds are the defaults: not recorded


def test_bounds_come_from_the_declaration(registered):
    assert check_bounds(registered, None) == {"kTop": (0.0, 1e5), "cTop": (0.0, 1e3)}
    assert check_bounds(registered, {"kTop": (0.0, 1e7)})["kTop"] == (0.0, 1e7)  # ceiling
    with pytest.raises(InputError, match=r"^bounds: kTop high must be in \[0, 1e\+07\] N·m/rad"):
        check_bounds(registered, {"kTop": (0.0, 2e7)})
    with pytest.raises(InputError, match="^bounds: unknown gain 'kP' for sx; allowed: kTop, cTop"):
        check_bounds(registered, {"kP": (0.0, 1.0)})
    # the config's [tuning.bounds] knows the registered strategy's names and limits
    got = tuning_from_dict({"tuning": {"bounds": {"cTop": [1.0, 50.0]}}})
    assert got["bounds"] == {"cTop": (1.0, 50.0)}
    with pytest.raises(ConfigError, match=r"cTop high must be in \[0, 100000\]|cTop high must "
                                          r"be in \[0, 1e\+05\]"):
        tuning_from_dict({"tuning": {"bounds": {"cTop": [0.0, 1e6]}}})


def test_a_parameter_with_a_positive_minimum_and_its_own_unit():
    """What issue 12's filters need: a time constant [s] that must stay above zero."""
    tau = Gain("tau", "s", (0.05, 2.0), 100.0, "filter time constant", minimum=0.01,
                initial=0.5)
    assert tau.check_pair((0.01, 100.0)) == (0.01, 100.0)
    with pytest.raises(InputError, match=r"^bounds: tau low must be in \[0.01, 100\] s"):
        tau.check_pair((0.0, 1.0))
    with pytest.raises(InputError, match=r"^bounds: tau low \(2\) must be <= high \(1\) s"):
        tau.check_pair((2.0, 1.0))
    with pytest.raises(ValueError, match="initial guess outside its bounds"):
        Gain("tau", "s", (0.05, 2.0), 100.0, minimum=0.01, initial=5.0)


def test_one_meaning_per_name(registered, monkeypatch):
    other = Gain("kTop", "N·m", (0.0, 10.0), 100.0)
    monkeypatch.setitem(STRATEGIES, "sy", Strategy("sy", (other,), (("kP1", "kTop"),),
                                                   "none", "top_rms"))
    with pytest.raises(ValueError, match="kTop is declared differently"):
        parameters()


def test_cost_and_wob_source_are_declared():
    assert [get_strategy(s).cost_has_bit_range for s in ("s1", "s2", "s3", "s4")] == \
        [False, False, True, True]
    with pytest.raises(InputError, match="^cost must be one of top_rms, top_rms_bit_range"):
        Strategy("sz", (KP,), (("kP1", "kP"),), "none", "rms")
    with pytest.raises(InputError, match="^wob_source must be one of none, top, bit"):
        Strategy("sz", (KP,), (("kP1", "kP"),), "surface", "top_rms")


def test_cli_help_lists_the_declared_strategies_and_units(registered, capsys):
    with pytest.raises(SystemExit):
        cli.main(["tune", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    # the ones tune takes (argparse may wrap a name at its hyphen)
    assert "s1, s2, s3, s4, s3-observed, s4-observed, pi-tuned, sx" in out.replace("- ", "-")
    assert "kTop 0…100000 N·m/rad" in out and "kW 0…1000 kN·s/rad" in out


@pytest.mark.parametrize("name,gains,law", [
    ("s1", {"kP": 1e4, "kD": 100.0}, (1e4, 0.0, 100.0, 0.0, 0.0)),
    ("s2", {"kP": 1e4, "kD": 100.0, "kW": 5.0}, (1e4, 0.0, 100.0, 0.0, 5.0)),
    ("s3", {"kP": 1e4, "kD": 100.0, "kW": 5.0}, (1e4, 0.0, 100.0, 0.0, 5.0)),
    ("s4", {"kP1": 1.0, "kP2": 2.0, "kD1": 3.0, "kD2": 4.0, "kW": 5.0}, (1.0, 2.0, 3.0, 4.0, 5.0)),
])
def test_each_strategy_feeds_the_general_law_as_stated(name, gains, law):
    """docs/model.md §7: S1-S3's kP and kD act on the top-drive (kP1, kD1), S4 has all."""
    s = get_strategy(name)
    one = s.law(gains)
    assert (one.kP1, one.kP2, one.kD1, one.kD2, one.kW) == law
    batch = s.law_batch(np.array([[gains[g] for g in s.gains]]))[0]
    assert batch == one
