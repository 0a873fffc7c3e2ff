"""Nothing lost, nothing misreported (issue 15, items 6-9, 12, 13): a full disk is a clean
error that keeps the checkpoint; outputs go exactly where they point (devices, FIFOs and
stdout written through, symlinks followed, mode and owner kept, inputs never overwritten,
the figure format from the extension); lock files never follow a symlink; inputs are read
from regular files only, with a size cap; crafted configs and checkpoints are clean errors."""
import errno
import math
import os
import shutil
import stat
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from stickslip import files
from stickslip.sweeps import maps
from stickslip.sweeps.checkpoint import Checkpoint, fingerprint
from stickslip.sweeps.maps import MapResult, run_map
from stickslip.core.metrics import WINDOW_SCORES
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, simulate
from stickslip.validation import CheckpointError, ConfigError

EXE = shutil.which("stickslip", path=str(Path(sys.executable).parent))
CMD = [EXE] if EXE else [sys.executable, "-m", "stickslip.cli"]
SHORT = SimSettings(duration=4.0)
RPM2, WOB2 = [60.0, 100.0], [200.0, 250.0]
SIM = ["simulate", "--duration", "2"]
ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


def cli(*args, cwd=None, timeout=120):
    return subprocess.run(CMD + list(args), capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)


def one_line_error(r, code, *fragments):
    assert r.returncode == code, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for f in fragments:
        assert f in lines[0], lines[0]


def leftovers(folder: Path):
    return [p.name for p in folder.iterdir() if p.name.startswith(".") and ".tmp" in p.name]


# --- item 6: a full disk -------------------------------------------------------------------
@pytest.fixture
def small_fs(tmp_path):
    """A 256 KiB tmpfs (root only); skipped with the reason where it cannot be mounted."""
    if not ROOT or shutil.which("mount") is None:
        pytest.skip("mounting a small tmpfs needs root and mount(8)")
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def fill(folder: Path, leave: int) -> Path:
    """Fill the filesystem, then free ``leave`` bytes (whole pages on tmpfs)."""
    filler = folder / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT)
    try:
        while True:
            os.write(fd, b"\0" * 4096)
    except OSError as e:
        assert e.errno == errno.ENOSPC
    finally:
        os.close(fd)
    os.truncate(filler, filler.stat().st_size - leave)
    return filler


def test_full_disk_map_keeps_checkpoint_and_resumes_without_recomputing(small_fs, case_counter):
    """8 KiB free: the checkpoint (<1 KiB, written twice over) fits, the 13 KB NetCDF does
    not. The write fails as an OSError (was: HDF5 RuntimeError, then a segfault), leaves no
    output and no temporary file, and keeps the checkpoint; with space again, the rerun
    computes nothing and equals an uninterrupted map."""
    reference = run_map("imposed", RPM2, WOB2, settings=SHORT, progress=False)
    n_reference = len(case_counter)
    filler = fill(small_fs, 8192)
    out = small_fs / "m.nc"
    with pytest.raises(OSError) as info:
        run_map("imposed", RPM2, WOB2, settings=SHORT, out=out, progress=False)
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(out)
    assert not out.exists() and leftovers(small_fs) == []
    assert (small_fs / "m.nc.ckpt").is_file()
    computed = len(case_counter)
    filler.unlink()
    result = run_map("imposed", RPM2, WOB2, settings=SHORT, out=out, progress=False)
    assert len(case_counter) == computed > n_reference  # nothing recomputed on the rerun
    assert MapResult.load(out).identical(reference) and result.identical(reference)
    assert not (small_fs / "m.nc.ckpt").exists()


@pytest.mark.slow
def test_full_disk_cli_is_one_line_exit_1(small_fs):
    fill(small_fs, 8192)
    r = cli("map", "--rpm", "60:100:2", "--wob", "200:250:2", "--duration", "4",
            "--out", str(small_fs / "m.nc"))
    one_line_error(r, 1, "No space left on device", "m.nc")
    assert not (small_fs / "m.nc").exists() and (small_fs / "m.nc.ckpt").is_file()
    assert leftovers(small_fs) == []


@pytest.mark.slow
def test_full_disk_plot_and_csv_are_clean_oserrors(small_fs):
    run = simulate(100.0, 245.0, settings=SimSettings(duration=20.0), sample_interval=0.01)
    fill(small_fs, 0)
    from stickslip.core.results import runs_to_csv
    for write, name in ((lambda p: runs_to_csv([run], p), "a.csv"),
                        (lambda p: run.plot(p), "a.png"), (lambda p: run.plot(p), "a.pdf")):
        with pytest.raises(OSError) as info:
            write(small_fs / name)
        assert info.value.errno == errno.ENOSPC, name
        assert not (small_fs / name).exists() and leftovers(small_fs) == []


# --- item 7: outputs go where they point, and nowhere else ------------------------------------
@pytest.mark.skipif(not ROOT, reason="mknod of a character device needs root")
def test_csv_into_a_character_device_writes_through(tmp_path):
    """A private null device (1, 3) stands in for /dev/null (which the unfixed code replaced
    with a regular file when run as root)."""
    dev = tmp_path / "null"
    os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    r = cli(*SIM, "--csv", str(dev))
    assert r.returncode == 0, r.stderr
    assert stat.S_ISCHR(os.lstat(dev).st_mode)  # still the device
    assert leftovers(tmp_path) == []


def test_csv_into_a_fifo_writes_through(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    r = cli(*SIM, "--csv", str(fifo))
    reader.join(timeout=60)
    assert r.returncode == 0, r.stderr
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    lines = got[0].decode().splitlines()
    assert lines[0].startswith("t_s,rpm_ref") and len(lines) == 202  # header + 0..2 s at 0.01


@pytest.mark.slow
def test_csv_dash_is_stdout_holding_only_the_csv(tmp_path):
    r = cli(*SIM, "--csv", "-", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("t_s,rpm_ref") and len(lines) == 202
    assert list(tmp_path.iterdir()) == []  # no file named '-'
    one_line_error(cli(*SIM, "--csv", "-", "--json"), 2, "standard output")
    one_line_error(cli(*SIM, "--plot", "-"), 2, "--plot", "standard output")


def test_csv_to_dev_stdout_redirected_to_a_file_appends_in_order(tmp_path):
    """stdout is a regular file here: the table, then the CSV, in that one file (the unfixed
    code replaced the file the shell had opened, losing the table)."""
    out = tmp_path / "out.txt"
    with open(out, "w") as f:
        r = subprocess.run(CMD + SIM + ["--csv", "/dev/stdout"], stdout=f, stderr=subprocess.PIPE,
                           text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = out.read_text().splitlines()
    assert lines[0].split()[:3] == ["RPM", "WOB", "kN"] and lines[2].startswith("t_s,")
    assert len(lines) == 2 + 202


@pytest.mark.slow
def test_symlink_output_writes_its_target_and_keeps_the_link(tmp_path):
    target = tmp_path / "real.csv"
    target.write_text("old\n")
    link = tmp_path / "link.csv"
    link.symlink_to("real.csv")
    r = cli(*SIM, "--csv", str(link))
    assert r.returncode == 0, r.stderr
    assert link.is_symlink() and os.readlink(link) == "real.csv"
    assert target.read_text().startswith("t_s,rpm_ref")
    dangling = tmp_path / "dangling.csv"
    dangling.symlink_to("missing.csv")
    one_line_error(cli(*SIM, "--csv", str(dangling)), 2, "symbolic link to a missing file")
    assert not (tmp_path / "missing.csv").exists()


def test_replacing_a_file_keeps_its_mode_and_owner(tmp_path):
    target = tmp_path / "out.csv"
    target.write_text("old\n")
    os.chmod(target, 0o640)
    owner = (1234, 4321) if ROOT else (os.getuid(), os.getgid())
    if ROOT:
        os.chown(target, *owner)
    files.atomic_write_text(target, "new\n")
    st = target.stat()
    assert target.read_text() == "new\n" and stat.S_IMODE(st.st_mode) == 0o640
    assert (st.st_uid, st.st_gid) == owner


@pytest.mark.parametrize("args", [
    SIM + ["--config", "{c}", "--csv", "{c}"],
    SIM + ["--config", "{c}", "--plot", "{c}.png", "--csv", "{c}.png"],
    ["map", "--rpm", "60:100:2", "--wob", "200:250:2", "--config", "{c}", "--out", "{c}"],
])
def test_an_output_equal_to_an_input_is_refused(tmp_path, args):
    c = tmp_path / "c.toml"
    c.write_text("[string]\ninertia_bit = 383.0\n")
    link = tmp_path / "c.toml.png"
    link.symlink_to("c.toml")  # the same file under another name
    r = cli(*[a.format(c=c) for a in args])
    one_line_error(r, 2, "must not be the input --config")
    assert c.read_text() == "[string]\ninertia_bit = 383.0\n"


@pytest.mark.parametrize("ext,magic", [("png", b"\x89PNG\r\n\x1a\n"), ("pdf", b"%PDF-"),
                                       ("svg", b"<?xml")])
@pytest.mark.slow
def test_plot_extension_chooses_the_format(tmp_path, ext, magic):
    out = tmp_path / f"p.{ext.upper() if ext == 'pdf' else ext}"
    r = cli(*SIM, "--plot", str(out))
    assert r.returncode == 0, r.stderr
    assert out.read_bytes().startswith(magic)


@pytest.mark.parametrize("name", ["p.jpg", "p", "p.png.txt"])
def test_plot_with_another_extension_is_refused_before_the_run(tmp_path, name):
    one_line_error(cli(*SIM, "--plot", str(tmp_path / name)), 2, "--plot", ".png, .pdf or .svg")
    one_line_error(cli("map", "--rpm", "60:100:2", "--wob", "200:250:2", "--plot",
                       str(tmp_path / name)), 2, "--plot")
    assert list(tmp_path.iterdir()) == []


# --- item 8: lock files never follow a symlink -------------------------------------------------
def test_a_planted_lock_symlink_is_refused_and_not_followed(tmp_path):
    victim = tmp_path / "victim"
    ckpt = tmp_path / "m.nc.ckpt"
    (tmp_path / "m.nc.ckpt.lock").symlink_to(victim)
    with pytest.raises(CheckpointError, match="lock file .* is a symbolic link"):
        Checkpoint(ckpt, "f" * 64, 4)
    assert not victim.exists()
    victim.write_text("precious\n")  # an existing target is not touched either
    with pytest.raises(CheckpointError, match="symbolic link"):
        Checkpoint(ckpt, "f" * 64, 4)
    assert victim.read_text() == "precious\n"


def test_a_planted_checkpoint_symlink_is_refused(tmp_path):
    victim = tmp_path / "victim"
    (tmp_path / "m.nc.ckpt").symlink_to(victim)
    with pytest.raises(CheckpointError, match="checkpoint .* is a symbolic link"):
        Checkpoint(tmp_path / "m.nc.ckpt", "f" * 64, 4)
    assert not victim.exists() and not (tmp_path / "m.nc.ckpt.lock").exists()


# --- item 9: inputs are regular files of bounded size -----------------------------------------
@pytest.mark.parametrize("make,match", [
    (lambda t: Path("/dev/zero"), "is a device, not a regular file"),
    (lambda t: (os.mkfifo(t / "fifo"), t / "fifo")[1], "is a FIFO, not a regular file"),
    (lambda t: t, "is a directory"),
    (lambda t: (t / "big.toml").write_bytes(b"#" * (2 << 20)) and t / "big.toml",
     "is too large"),
])
def test_config_must_be_a_regular_file_of_bounded_size(tmp_path, make, match):
    path = make(tmp_path)
    r = cli("selfcheck", "--config", str(path), timeout=60)  # unfixed: hangs on the FIFO
    one_line_error(r, 2, "config")
    assert match.split(" ")[-1] in r.stderr
    with pytest.raises(ConfigError, match=match):
        Parameters.from_toml(path)


def _map_fp(**kw):
    req = maps._request(kw.get("strategy", "imposed"), RPM2, WOB2, "rest", "nonlinear",
                        Parameters(), SHORT, None, None, False, 0)
    return req, fingerprint(req.identity())


def test_checkpoint_fifo_and_oversize_are_refused(tmp_path):
    req, fp = _map_fp()
    ckpt = tmp_path / "m.nc.ckpt"
    os.mkfifo(ckpt)
    with pytest.raises(CheckpointError, match="not a regular file"):
        run_map("imposed", RPM2, WOB2, settings=SHORT, checkpoint=ckpt, progress=False)
    ckpt.unlink()
    ckpt.write_bytes(b" " * (Checkpoint(tmp_path / "x", fp, 4).size_limit + 1))
    with pytest.raises(CheckpointError, match="is too large"):
        run_map("imposed", RPM2, WOB2, settings=SHORT, checkpoint=ckpt, progress=False)


# --- item 12: crafted configs and checkpoints ---------------------------------------------------
def test_deeply_nested_toml_is_a_clean_config_error(tmp_path):
    c = tmp_path / "deep.toml"
    c.write_text("a = " + "[" * 500 + "]" * 500 + "\n")
    with pytest.raises(ConfigError, match="nested too deeply"):
        Parameters.from_toml(c)
    one_line_error(cli(*SIM, "--config", str(c)), 2, "nested too deeply")


@pytest.mark.parametrize("text,match", [("[" * 100000, "nested too deeply"),
                                        ("1" * 100000, "corrupt")])
@pytest.mark.slow
def test_crafted_checkpoint_text_is_a_clean_error(tmp_path, text, match):
    ckpt = tmp_path / "m.nc.ckpt"
    ckpt.write_text(text)
    with pytest.raises(CheckpointError, match=match):
        run_map("imposed", RPM2, WOB2, settings=SHORT, checkpoint=ckpt, progress=False)
    r = cli("map", "--rpm", "60:100:2", "--wob", "200:250:2", "--duration", "4",
            "--out", str(tmp_path / "m.nc"))
    one_line_error(r, 2, "checkpoint", match)


GOOD = {"sss": 0.5, "status": "periodic", "stick_fraction": 0.25, "period_s": 3.0,
        "wob_excursion": 0.0, "peak_top_torque_knm": 12.0, "rms_top_torque_knm": 8.0,
        "mean_wob_kn": 245.0, "rms_speed_error_rpm": 0.0}


def _write_checkpoint(path, fp, records):
    """A checkpoint with a valid (recomputed) checksum holding ``records``."""
    c = Checkpoint(path, fp, 4)
    for k, rec in records.items():
        c.records[k] = rec  # bypass add(): any JSON value, as a crafted file could hold
    c.save()
    c.close()


@pytest.mark.parametrize("change,match", [
    ({"sss": None}, "sss must be a float"),
    ({"sss": "0.5"}, "sss must be a float"),
    ({"sss": -0.1}, "out of range"),
    # beyond any run that did not diverge (|w| <= DIVERGED_SPEED): impossible, refused
    ({"sss": 1e308}, "sss = 1e\\+308 is out of range"),
    ({"sss": float("nan")}, "NaN exactly when the run diverged"),
    ({"wob_excursion": -1.0}, "wob_excursion = -1.0 is out of range"),
    ({"status": "bogus"}, "status must be one of"),
    ({"status": 3}, "status must be one of"),
    ({"stick_fraction": 1.5}, "stick_fraction"),
    ({"period_s": 0.0}, "period_s"),
    ({"extra": 1.0}, "unexpected extra"),
    ({"sss": ...}, "missing sss"),
    ({"peak_top_torque_knm": -1.0}, "peak_top_torque_knm = -1.0 is out of range"),
    # a checkpoint written before the compare scoreboard's numbers: refused, naming them
    ({k: ... for k in WINDOW_SCORES},
     "missing mean_wob_kn, peak_top_torque_knm, rms_speed_error_rpm, rms_top_torque_knm"),
])
def test_checkpoint_records_are_validated_by_schema(tmp_path, change, match):
    req, fp = _map_fp()
    bad = {k: x for k, x in {**GOOD, **change}.items() if x is not ...}
    ckpt = tmp_path / "m.nc.ckpt"
    _write_checkpoint(ckpt, fp, {0: GOOD, 1: bad})
    with pytest.raises(CheckpointError, match=f"invalid record for point 1 .*{match}"):
        run_map("imposed", RPM2, WOB2, settings=SHORT, checkpoint=ckpt, progress=False)


def test_a_possible_record_with_a_recomputed_checksum_is_reused(tmp_path, case_counter):
    """Design choice (docs/choices.md): the checksum detects damage, not malice. SSS = 123 is
    far beyond any stick-slip seen, but within what the engine reports before it calls a
    run diverged (speeds up to 1e9 rad/s), so a well-formed record holding it is reused."""
    req, fp = _map_fp()
    ckpt = tmp_path / "m.nc.ckpt"
    recs = {k: dict(GOOD) for k in range(4)}
    recs[2]["sss"] = 123.0
    recs[3] = {"sss": float("nan"), "status": "diverged", "stick_fraction": float("nan"),
               "period_s": float("nan"), "wob_excursion": float("nan"),
               **{k: float("nan") for k in WINDOW_SCORES}}
    _write_checkpoint(ckpt, fp, recs)
    m = run_map("imposed", RPM2, WOB2, settings=SHORT, checkpoint=ckpt, progress=False)
    assert case_counter == [] and m.sss[1, 0] == 123.0 and math.isnan(m.sss[1, 1])


def test_tuned_checkpoint_records_need_their_gains(tmp_path):
    req = maps._request("s1", RPM2, WOB2, "rest", "nonlinear", Parameters(), SHORT, None,
                        None, False, 0)
    fp = fingerprint(req.identity())
    names = maps.get_strategy("s1").gains
    good = {**GOOD, "cost": 1.0, "gains": {g: 1.0 for g in names}, "evaluations": 10}
    ckpt = tmp_path / "m.nc.ckpt"
    for bad, match in (({k: x for k, x in good.items() if k != "gains"}, "missing gains"),
                       ({**good, "gains": {names[0]: 1.0}}, "gains must have exactly"),
                       ({**good, "gains": {g: "1" for g in names}}, "finite float"),
                       ({**good, "evaluations": True}, "evaluations")):
        _write_checkpoint(ckpt, fp, {0: good, 1: good, 2: good, 3: bad})
        with pytest.raises(CheckpointError, match=match):
            run_map("s1", RPM2, WOB2, settings=SHORT, checkpoint=ckpt, progress=False)


# --- item 13 (files and config) ---------------------------------------------------------------
def test_a_utf8_bom_in_a_config_is_stripped(tmp_path):
    """Decision (docs/choices.md): a BOM means nothing in UTF-8; it used to be refused as
    'Invalid statement (at line 1, column 1)', which names no cause."""
    plain, bom = tmp_path / "plain.toml", tmp_path / "bom.toml"
    text = "[string]\ninertia_bit = 300.0\n"
    plain.write_text(text)
    bom.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert Parameters.from_toml(bom) == Parameters.from_toml(plain)
    assert Parameters.from_toml(bom).string.inertia_bit == 300.0


@pytest.mark.parametrize("args,fragment", [
    (SIM + ["--config", ""], "config must be a file path"),
    (["map", "--out", ""], "--out must be a file path"),
    (["reproduce", "--out", ""], "--out must be a folder path"),
])
def test_empty_paths_are_refused(tmp_path, args, fragment):
    one_line_error(cli(*args, cwd=tmp_path), 2, fragment)
    assert list(tmp_path.iterdir()) == []


def test_a_too_long_file_name_is_reported_as_such(tmp_path):
    name = "x" * 300 + ".csv"
    one_line_error(cli(*SIM, "--csv", str(tmp_path / name)), 2, "file name too long")
    ok = "y" * 240 + ".csv"  # fits, though its temporary name would not have
    r = cli(*SIM, "--csv", str(tmp_path / ok))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / ok).is_file() and leftovers(tmp_path) == []
