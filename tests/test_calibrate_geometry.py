"""`calibrate` with a string from geometry (issue 11): the bit-rock law as for the lumped
string, and the string's modal damping ratio in place of its configured damping
(docs/model.md §12.3), from synthetic logs of a known chain."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from stickslip.analysis import calibrate
from stickslip.analysis.calibration import first_mode_ratio, with_modal_ratio
from stickslip.analysis.synthetic import synthetic_log, write_log
from stickslip.models.bitrock import TanhRationalLaw
from stickslip.cli import main
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, simulate
from stickslip.models.strings import GeometryString

ROOT = Path(__file__).resolve().parents[1]
XI_TRUE, XI_CONFIGURED = 0.05, 0.15


@pytest.fixture(scope="module")
def pipe() -> GeometryString:
    """examples/short_well_2km.toml in 250 m elements (8 flexible elements, rigid BHA)."""
    s = Parameters.from_toml(ROOT / "examples" / "short_well_2km.toml").string
    return dataclasses.replace(s, max_element_length=250.0)


def _log(pipe, noise_rpm, seed=0):
    truth = Parameters(string=with_modal_ratio(pipe, XI_TRUE))
    return synthetic_log(100.0, 245.0, params=truth, seed=seed, noise_rpm=noise_rpm,
                         noise_torque=100.0, noise_wob=1.0)


@pytest.fixture(scope="module")
def configured(pipe) -> Parameters:
    """The same pipe with a wrong damping (3x the truth)."""
    return Parameters(string=with_modal_ratio(pipe, XI_CONFIGURED))


@pytest.fixture(scope="module")
def noisy(pipe, configured):
    return calibrate(_log(pipe, noise_rpm=1.0), params=configured)


@pytest.mark.slow
def test_the_bit_law_is_recovered_on_a_chain(noisy):
    law, ref = noisy.params.bit_rock, TanhRationalLaw()
    # measured over seeds 0-2: b0 0.08-0.17 %, b1 3.5-4.2 %, b2 2.2-3.3 %, b3 3.4-4.9 %,
    # torque curve 0.6-1.2 %
    assert law.b0 * 245.0 / law.wob_calibration == pytest.approx(ref.b0, rel=5e-3)
    assert law.b1 == pytest.approx(ref.b1, rel=0.15)
    assert law.b2 == pytest.approx(ref.b2, rel=0.12)
    assert law.b3 == pytest.approx(ref.b3, rel=0.15)
    w = np.linspace(0.5, 26.0, 200)
    assert np.max(np.abs(law.torque(w, 245.0) / ref.torque(w, 245.0) - 1)) < 0.04


def test_the_pipe_is_kept_and_the_damping_fitted(noisy, pipe):
    s = noisy.params.string
    assert isinstance(s, GeometryString) and s.sections == pipe.sections
    assert s.damping.kind == "modal_ratio"
    assert noisy.match["start_modal_ratio"] == pytest.approx(XI_CONFIGURED, rel=1e-9)
    # the configured damping is left: the fitted ratio is far nearer the truth (measured
    # 0.041 with 1 RPM of speed noise, which widens the log's SSS; see the next test)
    assert abs(s.damping.value[0] - XI_TRUE) < 0.3 * abs(XI_CONFIGURED - XI_TRUE)
    assert any("string from geometry" in n for n in noisy.notes)


def test_the_modal_ratio_is_recovered_from_clean_speeds(pipe, configured):
    c = calibrate(_log(pipe, noise_rpm=0.0), params=configured)
    # measured 0.0486 (2.7 %); the second round's grid steps by 9 %
    assert c.params.string.damping.value[0] == pytest.approx(XI_TRUE, rel=0.10)
    assert first_mode_ratio(c.params.string) == pytest.approx(c.params.string.damping.value[0],
                                                              rel=1e-9)


def test_the_written_config_loads_the_calibrated_chain(tmp_path, noisy):
    p = tmp_path / "cal.toml"
    noisy.write_toml(p)
    params = Parameters.from_toml(p)
    assert params.string == noisy.params.string and params.bit_rock == noisy.params.bit_rock
    r = simulate(noisy.rpm, noisy.wob_kn, params=params,
                 settings=SimSettings(duration=noisy.match["horizon_s"]), record=False)
    assert r.sss == pytest.approx(noisy.match["sss_model"], rel=1e-9)


def test_cli_calibrate_takes_a_geometry_config(tmp_path, pipe, capsys):
    cfg = tmp_path / "string.toml"
    cfg.write_text((ROOT / "examples" / "short_well_2km.toml").read_text()
                   .replace("[string]\n", "[string]\nmax_element_length = 250.0\n", 1))
    log = write_log(_log(pipe, noise_rpm=1.0), tmp_path / "log.csv")
    out = tmp_path / "cal.toml"
    assert main(["calibrate", str(log), "--config", str(cfg), "--json", "--out", str(out)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["string"]["geometry"] is True and d["string"]["elements"] == 8
    # the example's damping is viscous per metre: the search starts from its first mode's ratio
    start = first_mode_ratio(Parameters.from_toml(cfg).string)
    assert d["string"]["start_modal_ratio"] == pytest.approx(start, rel=1e-12)
    assert main(["simulate", "--config", str(out), "--rpm", "100", "--wob", "245"]) == 0
    assert main(["calibrate", str(log), "--config", str(cfg)]) == 0
    assert "string from geometry (8 elements)" in capsys.readouterr().out
