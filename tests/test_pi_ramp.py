"""The stiff PI on a ramped set-point (parts/controllers/pi_ramp.py, docs/model.md §14.2):
a rig's start-up off bottom, on both steppers, and the CLI's --ramp, --off-bottom and
given gains."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from stickslip import cli
from stickslip.control.controllers import check_ramp, get_strategy
from stickslip.core.simulation import SimSettings, simulate
from stickslip.models.parameters import Parameters
from stickslip.validation import InputError

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "deviated_well.toml"
OFF = Parameters.from_toml(EXAMPLE).off_bottom()
RPM = np.pi / 30.0


@pytest.mark.parametrize("shape", ["lag", "linear"])
def test_the_top_drive_follows_the_ramped_set_point_on_both_steppers(shape):
    """60 RPM off bottom, S = 5 s, the stiff PI's rule: the top-drive speed follows the
    set-point (lag 60 (1 − e^(−t/5)), linear 60 min(t/5, 1) RPM) within the loop's own lag
    while the string winds up and breaks free (measured at most 1.13 and 1.56 RPM), and
    RODAS3 and RK4 give the same top-drive speed (measured within 1.5e-5 RPM on the lag,
    at RODAS3's error-controlled steps, 5.4e-3 on the linear ramp, whose corner RODAS3
    takes explicitly)."""
    law = dataclasses.replace(get_strategy("pi").law({}), ramp=(shape, 5.0))
    runs = {}
    for integrator in ("implicit", "rk4"):
        r = simulate(60.0, 0.0, control=law, params=OFF,
                     settings=SimSettings(duration=20.0, early_exit=False,
                                          integrator=integrator))
        runs[integrator] = np.asarray(r.series["top_speed"]) / RPM
    t = r.t
    want = 60.0 * (1.0 - np.exp(-t / 5.0)) if shape == "lag" else 60.0 * np.minimum(t / 5.0, 1.0)
    for w in runs.values():
        assert np.abs(w - want).max() < 2.0
    assert np.abs(runs["implicit"] - runs["rk4"]).max() < (5e-5 if shape == "lag" else 1.5e-2)


def test_a_ramp_is_checked_and_is_the_pi_strategys():
    assert check_ramp("lag:5") == ("lag", 5.0)
    assert check_ramp("linear:0.5") == ("linear", 0.5)
    for bad, match in (("lag", "linear:S or lag:S"), ("step:5", "--ramp must be one of"),
                       ("lag:0", "--ramp time must be > 0"), ("lag:x", "linear:S or lag:S")):
        with pytest.raises(InputError, match=match):
            check_ramp(bad)
    with pytest.raises(InputError, match="the pi strategy's"):
        dataclasses.replace(get_strategy("softtorque").law({}), ramp=("lag", 5.0))


def test_the_cli_runs_an_off_bottom_start_up_and_refuses_what_does_not_apply(capsys):
    base = ["simulate", "--config", str(EXAMPLE), "--rpm", "60", "--duration", "5"]
    assert cli.main(base + ["--off-bottom", "--strategy", "pi", "--gains", "kP=2e4,kI=500",
                            "--ramp", "lag:2", "--json"]) == 0
    out = capsys.readouterr().out
    assert '"wob_kN": 0.0' in out
    for extra, match in ((["--off-bottom", "--wob", "100"], "--wob: the bit is off bottom"),
                         (["--strategy", "s1", "--gains", "kP=1e4,kD=100", "--ramp", "lag:2"],
                          "--ramp ramps the set-point of --strategy pi"),
                         (["--strategy", "pi", "--ramp", "fast"], "linear:S or lag:S")):
        assert cli.main(base + extra) == 2
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1
    assert cli.main(["simulate", "--rpm", "60", "--off-bottom", "--duration", "5"]) == 2
    assert "give a [well]" in capsys.readouterr().err
