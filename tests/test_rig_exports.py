"""Logs as rigs export them: channel names that carry their units, ISO 8601 time stamps, a
downhole tool's sparse summary beside the surface channels, and the ranking that picks one
column where several match."""
import numpy as np
import pytest

from stickslip.analysis.logs import UNITS, Log, detect, unit_from_name
from stickslip.validation import InputError

#: a public surface export's header (1 Hz; the MWD column sparse)
HEADER = ["Time", "Bit Depth m", "Averaged RPM rpm", "Average Surface Torque kN.m",
          "Averaged WOB kkgf", "Rate of Penetration m/h", "MWD Stick-Slip PKtoPK RPM rpm"]


def write_export(path, n=600, mwd_every=30):
    """``n`` seconds of a surface export at 1 Hz from 2026-03-04T05:06:07Z."""
    t = np.arange(n)
    stamps = np.datetime64("2026-03-04T05:06:07") + t.astype("timedelta64[s]")
    rows = [",".join(HEADER)]
    for i in range(n):
        mwd = f"{40.0 + (i % 7):.1f}" if i % mwd_every == 0 else ""
        rows.append(f"{np.datetime_as_string(stamps[i])}Z,{2000.0 + 0.01 * i:.2f},"
                    f"{80.0 + np.sin(i / 3.0):.3f},{12.5 + np.cos(i / 5.0):.3f},{10.2:.2f},"
                    f"{36.0:.1f},{mwd}")
    path.write_text("\n".join(rows) + "\n")
    return path


def test_a_surface_export_is_mapped_with_its_units_and_its_start(tmp_path):
    log = Log.load(write_export(tmp_path / "rig.csv"))
    assert log.columns == {"time": "Time", "depth": "Bit Depth m",
                           "top_speed": "Averaged RPM rpm",
                           "top_torque": "Average Surface Torque kN.m",
                           "wob": "Averaged WOB kkgf", "rop": "Rate of Penetration m/h",
                           "bit_speed_pp": "MWD Stick-Slip PKtoPK RPM rpm"}
    assert log.units == {"time": "s", "depth": "m", "top_speed": "rpm", "top_torque": "kN.m",
                         "wob": "kkgf", "rop": "m/h", "bit_speed_pp": "rpm"}
    assert set(log.unit_from.values()) == {"name", "default"}   # time: seconds of the stamps
    np.testing.assert_array_equal(log.t, np.arange(600.0))
    assert log.iso(0) == "2026-03-04T05:06:07.000Z"
    assert log.iso(90.5) == "2026-03-04T05:07:37.500Z"
    # SI inside: 10.2 kkgf = 10.2 t-force = 100.03 kN; 36 m/h = 0.01 m/s; 12.5 kN.m
    assert log.data["wob"][0] == pytest.approx(10.2 * 9806.65, rel=1e-12)
    assert log.data["rop"][0] == pytest.approx(0.01, rel=1e-12)
    assert log.data["top_torque"][0] == pytest.approx(13.5e3, rel=1e-12)
    assert log.data["top_speed"][0] == pytest.approx(80.0 * np.pi / 30.0, rel=1e-12)
    pp = log.data["bit_speed_pp"]
    assert np.count_nonzero(np.isfinite(pp)) == 20 and pp[0] == pytest.approx(40 * np.pi / 30)


@pytest.mark.parametrize("kind,unit,si", [
    ("torque", "ft.lbf", 1.3558179483314004), ("torque", "kft.lbf", 1355.8179483314004),
    ("force", "klbf", 4448.2216152605), ("force", "lbf", 4.4482216152605),
    ("force", "kkgf", 9806.65), ("length", "ft", 0.3048),
    ("rate", "ft/h", 0.3048 / 3600), ("rate", "m/h", 1 / 3600)])
def test_the_field_units_convert_exactly(kind, unit, si):
    assert UNITS[kind][unit] == pytest.approx(si, rel=1e-15)


@pytest.mark.parametrize("channel,name,unit", [
    ("top_torque", "TQ kft-lbf", "kft.lbf"), ("top_torque", "Torque (ft.lbf)", "ft.lbf"),
    ("top_torque", "STOR_kN.m", "kN.m"), ("wob", "WOB klbf", "klbf"),
    ("wob", "Averaged WOB kkgf", "kkgf"), ("rop", "ROP ft/h", "ft/h"),
    ("rop", "Rate of Penetration m/h", "m/h"), ("depth", "Bit Depth ft", "ft")])
def test_units_are_read_from_names(channel, name, unit):
    assert unit_from_name(channel, name) == unit


def test_several_matches_are_ranked_and_a_tie_is_refused():
    # the channel's place named beats a bare name; an average beats a single sample
    assert detect(["time", "RPM", "Surface RPM"])["top_speed"] == "Surface RPM"
    assert detect(["time", "Surface Torque", "Avg Surface Torque"])["top_torque"] == \
        "Avg Surface Torque"
    assert detect(["time", "Hole Depth", "Bit Depth"]) == {
        "time": "time", "hole_depth": "Hole Depth", "depth": "Bit Depth"}
    # summaries are never the channel they summarise
    m = detect(["time", "RPM", "RPM max", "Torque", "Torque StDev"])
    assert m == {"time": "time", "top_speed": "RPM", "top_torque": "Torque"}
    with pytest.raises(InputError, match=r"^channel top_speed: ambiguous, the columns "
                                         r"'Surface RPM', 'TD RPM' all match"):
        detect(["time", "Surface RPM", "TD RPM"])
