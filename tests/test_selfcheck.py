"""`stickslip selfcheck`: every check passes on the study's parameters, the output is
structured, failures give exit status 1 and bad input exit status 2."""
import json
import math
import subprocess
import sys

import pytest

from stickslip import cli, selfcheck
from stickslip.parameters import Parameters
from stickslip.simulation import SimSettings, simulate


def test_cli_selfcheck_json_all_pass():
    p = subprocess.run([sys.executable, "-m", "stickslip.cli", "selfcheck", "--json"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    data = json.loads(p.stdout)
    assert data["passed"] is True
    names = [c["name"] for c in data["checks"]]
    assert names == list(selfcheck.CHECK_NAMES)
    for c in data["checks"]:
        assert set(c) == {"name", "value", "threshold", "passed", "description"}
        assert c["passed"] is True and math.isfinite(c["value"])
    by = {c["name"]: c for c in data["checks"]}
    assert 3.5 <= by["rk4_order"]["value"] <= 4.5
    assert by["rk4_order"]["threshold"] == [3.5, 4.5]
    assert by["scipy_imposed"]["value"] < 1e-3 and by["scipy_s2"]["value"] < 1e-3
    assert by["energy_balance"]["value"] < 1e-5


def test_failing_check_exits_1_and_says_fail(monkeypatch, capsys):
    bad = selfcheck.CheckResult("energy_balance", 0.5, 1e-5, False, "forced failure")
    monkeypatch.setattr(selfcheck, "run_all", lambda params=None: [bad])
    assert cli.main(["selfcheck"]) == 1
    assert "FAIL" in capsys.readouterr().out
    assert cli.main(["selfcheck", "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["passed"] is False


def test_a_check_that_raises_is_a_failed_check(monkeypatch):
    def boom(params):
        raise RuntimeError("solver exploded")
    monkeypatch.setattr(selfcheck, "CHECKS", (boom,))
    monkeypatch.setattr(selfcheck, "CHECK_NAMES", ("boom",))
    [r] = selfcheck.run_all()
    assert r.name == "boom" and not r.passed and "solver exploded" in r.description


def test_bad_config_exits_2(tmp_path, capsys):
    assert cli.main(["selfcheck", "--config", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err
    assert "not found" in err and "Traceback" not in err


def test_energy_residual_has_teeth():
    """Evaluated with the wrong damping, the balance is off by far more than its threshold."""
    params = Parameters()
    run = simulate(60.0, 245.0, settings=SimSettings(duration=30.0))
    from stickslip.metrics import energy_residual, energy_terms
    terms = energy_terms(run, params)
    res, w_in = energy_residual(terms), terms["w_in"]
    assert abs(res) / w_in < 1e-5
    wrong = params.with_string(damping=1.1 * params.string.damping)
    res_wrong = energy_residual(energy_terms(run, wrong))
    assert abs(res_wrong) / w_in > 1e-2


def test_scipy_solution_reproduces_the_steady_rotation():
    """The self-check's own scipy model: from rest under a stiff S1 loop at a stable point it
    ends turning at w_ref with the pipe twisted by -T_bit(w_ref) / k (spec §6)."""
    from stickslip.controllers import ControlLaw
    from stickslip.models import RPM
    params = Parameters()
    sol = selfcheck.scipy_solution(params, 100.0, 200.0,
                                   ControlLaw(kP1=1e4, kD1=100.0, kW=100.0, wob_source="bit"),
                                   duration=200.0, rtol=1e-9)
    th0, thb, th0d, thbd = sol(200.0)
    w = 100.0 * RPM
    assert thbd == pytest.approx(w, rel=1e-6) and th0d == pytest.approx(w, rel=1e-6)
    k = params.string.stiffness
    assert th0 - thb == pytest.approx(-params.bit_rock.torque(w, 200.0) / k, rel=1e-6)
