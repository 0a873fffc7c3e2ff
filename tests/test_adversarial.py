"""Adversarial variants of the issue-15 attacks (outputs, inputs, streams) on the commands
that came after them: analyze, calibrate, modes; and spellings of standard output other than
``-``. Each case failed before its fix; all run in process through ``cli.main``.
"""
import os

import pytest

from stickslip import cli
from stickslip.analysis.synthetic import synthetic_log, write_log


@pytest.fixture(scope="module")
def log_csv(tmp_path_factory):
    # 60 s of stick-slip at 100 RPM, 245 kN (SSS about 1.2)
    return write_log(synthetic_log(duration=60.0), tmp_path_factory.mktemp("log") / "log.csv")


def _one_line(capsys, *words):
    cap = capsys.readouterr()
    assert cap.err.count("\n") == 1 and "Traceback" not in cap.err, cap.err
    for w in words:
        assert w in cap.err, cap.err
    return cap


def test_analyze_csv_onto_its_own_log_is_refused(log_csv, capsys):
    """``analyze log.csv --csv log.csv`` replaced the measured log by a metrics table."""
    before = log_csv.read_bytes()
    assert cli.main(["analyze", str(log_csv), "--csv", str(log_csv)]) == 2
    _one_line(capsys, "--csv", "FILE")
    assert log_csv.read_bytes() == before


def test_calibrate_out_onto_its_config_or_log_is_refused(log_csv, tmp_path, capsys):
    """``calibrate --config c.toml --out c.toml`` replaced the config (its other sections and
    comments lost) by the fitted parameters; the log as --out is refused the same way."""
    cfg = tmp_path / "c.toml"
    cfg.write_text("[string]\ninertia_bit = 400.0\n")
    before = cfg.read_bytes()
    assert cli.main(["calibrate", str(log_csv), "--config", str(cfg), "--out", str(cfg)]) == 2
    _one_line(capsys, "--out", "--config")
    assert cfg.read_bytes() == before
    assert cli.main(["calibrate", str(log_csv), "--out", str(log_csv)]) == 2
    _one_line(capsys, "--out", "FILE")


def test_modes_plot_onto_its_config_is_refused(tmp_path, capsys):
    cfg = tmp_path / "c.svg"  # a config with a figure's name is still the input
    cfg.write_text("[string]\ninertia_bit = 400.0\n")
    assert cli.main(["modes", "--config", str(cfg), "--plot", str(cfg)]) == 2
    _one_line(capsys, "--plot", "--config")
    assert cfg.read_text() == "[string]\ninertia_bit = 400.0\n"


def test_analyze_csv_dash_refused_before_the_work(log_csv, capsys):
    """``analyze --csv -`` passed the up-front check, printed the report (or the JSON) and
    only then failed with "'-' ... not supported here"; it is refused before any output."""
    for extra in ([], ["--json"]):
        assert cli.main(["analyze", str(log_csv), "--csv", "-", *extra]) == 2
        cap = _one_line(capsys, "--csv")
        assert cap.out == ""


@pytest.mark.parametrize("spelling", ["/dev/stdout", "/dev/fd/1"])
def test_simulate_csv_to_stdout_by_another_name_and_json(spelling, capsys):
    """``--csv /dev/stdout --json`` mixed CSV and JSON on standard output (only ``--csv -``
    was refused)."""
    assert cli.main(["simulate", "--duration", "5", "--csv", spelling, "--json"]) == 2
    cap = _one_line(capsys, "--csv", "--json", "standard output")
    assert cap.out == ""


@pytest.mark.parametrize("kind", ["fifo", "zero", "link_to_zero"])
def test_log_that_is_a_fifo_or_device_is_named_so(kind, tmp_path, capsys):
    """A FIFO or /dev/zero as the log was reported "is empty" (its size reads 0)."""
    p = tmp_path / "log.csv"
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "link_to_zero":
        p.symlink_to("/dev/zero")
    else:
        p = "/dev/zero"
    assert cli.main(["analyze", str(p)]) == 2
    _one_line(capsys, "not a regular file", "FIFO" if kind == "fifo" else "device")


def test_analyze_every_below_the_sample_interval_is_refused(log_csv, capsys):
    """``--every 1e-6`` on a 100 Hz log built 6e7 windows one by one (a hang; 1e-9 ran out
    of memory and blamed "grid, horizon or batch"): refused up front, naming --every's
    minimum, the mean sample interval (0.01 s here)."""
    assert cli.main(["analyze", str(log_csv), "--every", "1e-6"]) == 2
    _one_line(capsys, "every must be at least", "0.01 s")
    # at the interval itself every window holds its 2 samples: accepted
    assert cli.main(["analyze", str(log_csv), "--every", "0.01", "--json"]) == 0
    import json
    windows = json.loads(capsys.readouterr().out)["windows"]
    # 5999 windows of 2 samples; those where the bit stands still have no severity
    assert 3000 < len(windows) < 6000 and {w["samples"] for w in windows} == {2}


def test_config_with_a_100000_digit_integer_is_one_line(tmp_path, capsys):
    """tomllib raises a plain ValueError (Python's int-digit limit) past 4300 digits: it
    escaped as a traceback, exit 1. The checkpoint reader had the fix, the config not."""
    cfg = tmp_path / "big.toml"
    cfg.write_text("[string]\ninertia_bit = " + "9" * 100000 + "\n")
    assert cli.main(["simulate", "--config", str(cfg), "--duration", "5"]) == 2
    _one_line(capsys, "config", "big.toml", "not a parameter file")


def test_rk4_order_with_a_stiff_string_is_skipped_not_failed():
    """With natural_frequency = 1e4 rad/s the stability bound sets the step below every h
    of the check: the three runs were identical and the check said FAIL (order NaN)."""
    from stickslip.models.parameters import Parameters
    from stickslip.core.selfcheck import rk4_order

    stiff = Parameters.from_dict({"string": {"natural_frequency": 1e4}})
    r = rk4_order(stiff)
    assert r.status == "skipped" and "stability bound" in r.skipped
    r = rk4_order(Parameters())  # the default string: h is halved, order measured
    assert r.status == "passed" and 3.5 <= r.value <= 4.5


def _tuned_checkpoint(path, bad, bounds=None):
    """A 2 x 2 tuned (s1) map's checkpoint, recomputed checksum, point 3 replaced by ``bad``
    (``bounds``: the map's gain bounds, as run_map's argument)."""
    from stickslip.sweeps import maps
    from stickslip.sweeps.checkpoint import Checkpoint, fingerprint
    from stickslip.models.parameters import Parameters
    from stickslip.core.simulation import SimSettings

    short = SimSettings(duration=4.0)
    req = maps._request("s1", [60.0, 100.0], [200.0, 250.0], "rest", "nonlinear",
                        Parameters(), short, None, None, False, 0, bounds=bounds)
    good = {"sss": 0.5, "status": "periodic", "stick_fraction": 0.25, "period_s": 3.0,
            "wob_excursion": 0.0, "peak_top_torque_knm": 12.0, "rms_top_torque_knm": 8.0,
            "mean_wob_kn": 245.0, "rms_speed_error_rpm": 0.1,
            "cost": 1.0, "gains": {"kP": 1.0, "kD": 1.0}, "evaluations": 10}
    c = Checkpoint(path, fingerprint(req.identity()), 4)
    for k in range(4):
        c.records[k] = {**good, **bad} if k == 3 else good
    c.save()
    c.close()
    return short


@pytest.mark.parametrize("bad,match", [
    ({"evaluations": 10 ** 4000}, "evaluations must be a positive 64-bit integer"),
    ({"gains": {"kP": 1e308, "kD": 1.0}}, r"gain kP must be a finite float in \[0, 100000\]"),
    ({"gains": {"kP": 1.0, "kD": -5.0}}, r"gain kD must be a finite float in \[0, 1000\]"),
])
def test_tuned_checkpoint_values_beyond_the_schema(tmp_path, bad, match):
    """A crafted tuned checkpoint (checksum recomputed): a 4001-digit ``evaluations`` gave
    an OverflowError traceback while building the dataset; a gain outside the study's bounds
    passed the schema and was then reported as if the user had typed it ("kP must be in
    [0, 100000] N·m/rad")."""
    from stickslip.sweeps.maps import run_map
    from stickslip.validation import CheckpointError

    ckpt = tmp_path / "m.nc.ckpt"
    short = _tuned_checkpoint(ckpt, bad)
    with pytest.raises(CheckpointError, match=f"checkpoint .*point 3 .*{match}"):
        run_map("s1", [60.0, 100.0], [200.0, 250.0], settings=short, checkpoint=ckpt,
                progress=False)
    # refused, the checkpoint is kept for the user to look at, and no lock file is left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.nc.ckpt"]


def test_tuned_checkpoint_gains_are_checked_against_the_maps_own_bounds(tmp_path):
    """A map tuned within user bounds (kP up to 2e5) keeps gains beyond the study's 1e5: its
    checkpoint resumes; a gain beyond the map's own bound is refused, naming that bound."""
    from stickslip.sweeps.maps import run_map
    from stickslip.validation import CheckpointError

    wide = {"kP": (0.0, 2e5)}
    ok, out = tmp_path / "ok.nc.ckpt", tmp_path / "bad.nc.ckpt"
    short = _tuned_checkpoint(ok, {"gains": {"kP": 1.5e5, "kD": 1.0}}, bounds=wide)
    m = run_map("s1", [60.0, 100.0], [200.0, 250.0], settings=short, checkpoint=ok,
                progress=False, bounds=wide)
    assert m.gains["kP"][1, 1] == 1.5e5 and m.gains["kP"][0, 0] == 1.0  # nothing recomputed
    _tuned_checkpoint(out, {"gains": {"kP": 2.5e5, "kD": 1.0}}, bounds=wide)
    with pytest.raises(CheckpointError, match=r"gain kP must be a finite float in \[0, 200000\]"):
        run_map("s1", [60.0, 100.0], [200.0, 250.0], settings=short, checkpoint=out,
                progress=False, bounds=wide)


# the console script in a child, with a marker file touched when cli.main has returned (the
# command done, its outputs written); before the fix the script was sys.exit(cli.main())
_CHILD = """
import pathlib, sys
from stickslip import cli
mark = pathlib.Path(sys.argv.pop())
real = cli.main
def main(argv=None):
    status = real(argv)
    mark.touch()
    return status
cli.main = main
(cli.script if hasattr(cli, "script") else lambda: sys.exit(cli.main()))()
"""


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
@pytest.mark.slow
def test_a_signal_after_the_command_is_done_keeps_exit_0(sig, tmp_path):
    """Once main has returned the command is done; Python's shutdown then took 0.3-0.5 s
    with its handlers reset, and a Ctrl-C or kill there exited 130/143 silently (3 of 3
    tries from the shell): a finished run reported as killed. Now the status stays 0."""
    import signal
    import subprocess
    import sys
    import time

    png, mark = tmp_path / "s.png", tmp_path / "done"
    p = subprocess.Popen([sys.executable, "-c", _CHILD, "simulate", "--duration", "5",
                          "--plot", str(png), str(mark)], stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE)
    try:
        while not mark.exists() and p.poll() is None:
            time.sleep(0.005)  # polling for the marker, not timing anything
        p.send_signal(getattr(signal, sig))
        err = p.communicate(timeout=300)[1]
    finally:
        p.kill()
    assert p.returncode == 0 and err == b"", (p.returncode, err)
    assert png.read_bytes().startswith(b"\x89PNG")


# --- wording: the second adversarial run ---------------------------------------------------

def test_a_huge_tuning_frequency_is_named_not_its_gain(capsys):
    """``reflection --f-c 1e308`` said "ki must be a finite number"."""
    assert cli.main(["reflection", "--f-c", "1e308"]) == 2
    _one_line(capsys, "f_c must be in (0, 10000] Hz, got 1e+308")
    assert cli.main(["reflection", "--f-c", "0.2", "--json"]) == 0


def test_an_empty_uncertainty_table_shows_the_form_to_write(tmp_path, capsys):
    cfg = tmp_path / "u.toml"
    cfg.write_text("[uncertainty]\n")
    assert cli.main(["map", "--config", str(cfg), "--samples", "4", "--rpm", "60:60:1",
                     "--wob", "100:100:1"]) == 2
    cap = _one_line(capsys, '"key" = { dist = ... } entries')
    assert "{{" not in cap.err


def test_a_drawn_geometry_that_is_no_string_is_refused_as_a_sample(tmp_path, capsys):
    """An inner diameter drawn above the outer one was refused as if the config said so."""
    cfg = tmp_path / "g.toml"
    cfg.write_text('[string]\ntop_drive_inertia = 2900.0\nmax_element_length = 500.0\n'
                   '[string.damping]\nmodal_ratio = 0.05\n[[string.section]]\nlength = 2000.0\n'
                   'od = 5.0\nid = 4.276\ndiameter_unit = "in"\nmaterial = "steel"\n'
                   '[uncertainty]\n"string.section[1].id" = { dist = "uniform", low = 0.10, '
                   'high = 0.13 }\n')
    assert cli.main(["map", "--config", str(cfg), "--samples", "16", "--rpm", "60:60:1",
                     "--wob", "100:100:1"]) == 2
    _one_line(capsys, "[uncertainty] sample 5 (seed 0) (string.section[1].id = 0.127383) is "
                      "not a valid model", "must be < string.section[1].od", "narrow")


def test_a_window_may_start_with_a_minus_without_an_equals_sign(log_csv, capsys):
    """``--window -5:10`` needed ``--window=-5:10`` (argparse read -5:10 as an option)."""
    assert cli.main(["analyze", str(log_csv), "--window", "-5:10", "--json"]) == 0
    a = capsys.readouterr().out
    assert cli.main(["analyze", str(log_csv), "--window=-5:10", "--json"]) == 0
    assert capsys.readouterr().out == a


def _no_warnings(argv, capsys):
    """``cli.main(argv)`` with every warning recorded: (exit status, stderr, warnings)."""
    import warnings
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        rc = cli.main(argv)
    return rc, capsys.readouterr().err, [str(w.message) for w in seen]


def test_a_text_time_column_pandas_cannot_infer_is_one_line(tmp_path, capsys):
    p = tmp_path / "odd.csv"
    p.write_text("time,bit_speed_rpm\n" + "".join(f"12-{i % 28 + 1:02d}-2024 x{i},{60 + i % 7}\n"
                                                  for i in range(200)))
    rc, err, seen = _no_warnings(["analyze", str(p)], capsys)
    assert rc == 2 and err.count("\n") == 1 and "column 'time' is not numeric" in err
    assert seen == []


def test_a_plain_hdf5_log_reads_without_a_warning(tmp_path, capsys):
    import h5py
    import numpy as np
    p = tmp_path / "plain.h5"
    t = np.arange(2000) * 0.01
    with h5py.File(p, "w") as f:
        f["t"] = t
        f["bit_speed_rpm"] = 60.0 + 40.0 * np.sin(2.0 * np.pi * t / 4.0)
    rc, err, seen = _no_warnings(["analyze", str(p), "--json"], capsys)
    assert rc == 0 and seen == [], seen


def test_a_section_too_short_to_be_a_pipe_is_refused_by_name(tmp_path, capsys):
    """1e-300 m overflowed the element stiffness: RuntimeWarnings, then a traceback."""
    cfg = tmp_path / "tiny.toml"
    cfg.write_text('[string]\ntop_drive_inertia = 2900.0\n[string.damping]\nmodal_ratio = 0.05\n'
                   '[[string.section]]\nlength = 1e-300\nod = 0.127\nid = 0.10861\n')
    rc, err, seen = _no_warnings(["simulate", "--config", str(cfg), "--rpm", "60", "--wob",
                                  "100"], capsys)
    assert rc == 2 and err.count("\n") == 1 and seen == []
    assert "string.section[1].length must be at least 0.001 m, got 1e-300 m" in err


# --- CSV as rigs and spreadsheets write it ------------------------------------------------

def _sine_rows(n=3000, t0=5.0):
    import math
    return [(t0 + i / 100.0, 60.0 + 40.0 * math.sin(2 * math.pi * i / 400.0)) for i in range(n)]


def test_a_decimal_comma_is_seen_past_integer_first_rows(tmp_path, capsys):
    """A semicolon file whose first rows are integers (0;60) was read with a decimal point
    ("not numeric"): the comma is looked for over SNIFF_ROWS rows, not two."""
    lines = ["t_s;bit_speed_rpm"] + [f"{i};60" for i in range(5)]
    lines += [f"{t:.2f};{w:.4f}".replace(".", ",") for t, w in _sine_rows()]
    p = tmp_path / "semi.csv"
    p.write_text("\n".join(lines) + "\n")
    assert cli.main(["analyze", str(p), "--json"]) == 0
    import json
    d = json.loads(capsys.readouterr().out)
    assert d["samples"] == 3005 and abs(d["bit_rpm_max"] - 100.0) < 1e-3


def test_a_latin1_header_reads_and_encoding_can_be_named(tmp_path, capsys):
    p = tmp_path / "lat.csv"
    body = "".join(f"{t:.2f},{w:.4f},20\n" for t, w in _sine_rows())
    p.write_bytes("t_s,bit_speed_rpm,Temp \xb0C\n".encode("latin-1") + body.encode())
    assert cli.main(["analyze", str(p)]) == 0          # auto: UTF-8 fails, Latin-1 reads
    auto = capsys.readouterr().out
    assert cli.main(["analyze", str(p), "--encoding", "cp1252"]) == 0
    assert capsys.readouterr().out == auto
    assert cli.main(["analyze", str(p), "--encoding", "klingon"]) == 2
    _one_line(capsys, "encoding: unknown text encoding 'klingon'")


def test_a_quoted_header_name_with_a_comma_is_one_column(tmp_path, capsys):
    p = tmp_path / "quoted.csv"
    p.write_text('t_s,"bit speed, rpm",note\n'
                 + "".join(f"{t:.2f},{w:.4f},1\n" for t, w in _sine_rows()))
    assert cli.main(["analyze", str(p), "--json"]) == 0
    import json
    d = json.loads(capsys.readouterr().out)
    assert d["channels"]["bit_speed"]["column"] == "bit speed, rpm"


def test_a_header_only_csv_says_it_has_no_data(tmp_path, capsys):
    p = tmp_path / "head.csv"
    p.write_text("t_s,bit_speed_rpm\n")
    assert cli.main(["analyze", str(p)]) == 2
    _one_line(capsys, "has a header row but no data rows")


def test_a_2_gb_nul_file_is_refused_before_it_is_read(tmp_path, capsys):
    """It took analyze to 4.4 GB of memory; a sparse 2 GB file costs the test nothing."""
    p = tmp_path / "nul.csv"
    with open(p, "wb") as f:
        f.truncate(2 << 30)
    assert cli.main(["analyze", str(p)]) == 2
    _one_line(capsys, "holds NUL bytes: a binary file, not a text log")


def test_a_text_log_too_large_for_the_memory_is_refused_with_its_size(log_csv, capsys,
                                                                      monkeypatch):
    """A 2 GB CSV of padding took analyze to 21 GB of 24: the parse's memory (10 bytes a
    byte) is checked against half the available memory first (here 1 MB available)."""
    from stickslip.core import budget
    monkeypatch.setattr(budget, "available_memory", lambda: 1_000_000)
    assert cli.main(["analyze", str(log_csv)]) == 2
    size = budget.fmt_bytes(log_csv.stat().st_size)
    _one_line(capsys, f"is {size}: reading it as text needs about", "more than half the "
              "available memory (1 MB)")
