"""Safe files (issue 6 item 4): every output is written atomically through
stickslip.files (temporary file beside the target, flushed, then os.replace), config is parsed
as data only, and concurrent writers of one path leave one complete file."""
import ast
import csv
import os
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import stickslip
from stickslip import files
from stickslip.core.simulation import SimSettings, simulate, simulate_batch
from stickslip.validation import InputError

SRC = Path(stickslip.__file__).parent
MODULES = sorted(p for p in SRC.rglob("*.py"))  # subpackages too
EXE = shutil.which("stickslip", path=str(Path(sys.executable).parent))
CMD = [EXE] if EXE else [sys.executable, "-m", "stickslip.cli"]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def leftovers(folder: Path):
    """Temporary files of atomic writes (hidden, '.tmp' in the name)."""
    return [p.name for p in folder.iterdir() if p.name.startswith(".") and ".tmp" in p.name]


# --- atomic_path itself ----------------------------------------------------------------------
def test_atomic_write_creates_complete_file_with_normal_mode(tmp_path):
    target = tmp_path / "out.txt"
    files.atomic_write_text(target, "hello\n")
    assert target.read_text() == "hello\n"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask  # not mkstemp's 0600
    assert leftovers(tmp_path) == []


def test_atomic_path_temp_is_beside_target(tmp_path):
    target = tmp_path / "x.png"
    with files.atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".x.png.") and tmp.suffix == ".png"
        assert not target.exists()  # nothing under the target's name until the rename
        tmp.write_bytes(b"data")
    assert target.read_bytes() == b"data"


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_failed_write_leaves_old_file_and_no_temp(tmp_path, exc):
    target = tmp_path / "out.csv"
    target.write_text("old complete content\n")
    with pytest.raises(type(exc)):
        with files.atomic_path(target) as tmp:
            tmp.write_text("half writ")
            raise exc
    assert target.read_text() == "old complete content\n"
    assert leftovers(tmp_path) == []


def test_failed_rename_leaves_nothing(tmp_path, monkeypatch):
    def fail(*a):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(files.os, "replace", fail)
    with pytest.raises(OSError):
        files.atomic_write_bytes(tmp_path / "a.bin", b"x" * 1000)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("bad,match", [
    (lambda t: t, "is a directory"),
    (lambda t: t / "missing" / "x.csv", "folder .* does not exist"),
    (lambda t: Path("/proc/x.csv"), "folder /proc is not writable"),
    (lambda t: "", "must be a file path"),
    (lambda t: None, "must be a file path"),
    (lambda t: 5, "must be a file path"),
])
def test_check_writable_rejects(tmp_path, bad, match):
    with pytest.raises(InputError, match=match):
        files.check_writable(bad(tmp_path), "--csv")
    with pytest.raises(InputError, match=match):  # and every writer through atomic_path
        files.atomic_write_text(bad(tmp_path), "x")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into read-only folders")
def test_check_writable_read_only_folder(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(InputError, match="not writable"):
            files.check_writable(ro / "x.csv")
    finally:
        ro.chmod(0o755)


def test_check_writable_leaves_no_probe(tmp_path):
    files.check_writable(tmp_path / "x.csv")
    assert list(tmp_path.iterdir()) == []


# --- every writer goes through atomic_path: static audit of the source --------------------------
#: calls that create files; their target must be the temporary path of `with atomic_path`
PATH_METHODS = {"write_text", "write_bytes"}                   # target.write_text(...)
PATH_ARG_CALLS = {"savefig", "to_netcdf", "to_csv", "to_json", "to_zarr", "tofile", "imsave",
                  "dump", "savemat"}  # f(target, ...)
NUMPY_SAVERS = {"save", "savez", "savez_compressed", "savetxt"}  # np.save(target, ...)
#: open() for writing that is not an output, by (module, reason)
OPEN_ALLOWED = {"checkpoint.py": "the lock file beside a checkpoint (holds no data)",
                "synthetic.py": "the MAT v7.3 header, written into the atomic_path temporary"}
#: to_zarr() into a store, by (module, reason): a store is a folder, not a file
ZARR_ALLOWED = {"store.py": "built in a hidden folder beside its path and renamed into place, "
                            "then written chunk file by chunk file, each replaced atomically "
                            "by zarr's local store (tests/test_store.py kills it mid-write)"}


def _with_atomic_names(tree) -> set[str]:
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.With, ast.AsyncWith)):
            for item in node.items:
                f = item.context_expr
                fname = getattr(getattr(f, "func", None), "attr", None) or \
                    getattr(getattr(f, "func", None), "id", None)
                if fname == "atomic_path" and isinstance(item.optional_vars, ast.Name):
                    names.add(item.optional_vars.id)
        # an in-memory buffer (buf = io.BytesIO()) creates no file; its bytes then go to
        # atomic_write_bytes
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Call):
            f = node.value.func
            if getattr(f, "attr", None) == "BytesIO" or getattr(f, "id", None) == "BytesIO":
                names.update(t.id for t in node.targets if isinstance(t, ast.Name))
    return names


def _writer_violations(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    ok_names = _with_atomic_names(tree)
    bad = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
        where = f"{path.name}:{node.lineno}"
        if name in PATH_METHODS and isinstance(f, ast.Attribute):
            if not (isinstance(f.value, ast.Name) and f.value.id in ok_names):
                bad.append(f"{where} {name} not on an atomic_path temporary")
        elif (name in PATH_ARG_CALLS or (name in NUMPY_SAVERS and isinstance(f, ast.Attribute)
                                         and getattr(f.value, "id", "") in ("np", "numpy"))) \
                and node.args:
            target = node.args[0] if name != "dump" else (node.args[1] if len(node.args) > 1 else None)
            if (name == "dump" and target is None) or (name == "to_zarr"
                                                        and path.name in ZARR_ALLOWED):
                continue
            if not (isinstance(target, ast.Name) and target.id in ok_names):
                bad.append(f"{where} {name}() not into an atomic_path temporary")
        elif name == "open" and isinstance(f, ast.Name):
            mode = node.args[1] if len(node.args) > 1 else next(
                (k.value for k in node.keywords if k.arg == "mode"), None)
            m = mode.value if isinstance(mode, ast.Constant) else ("?" if mode is not None else "r")
            if any(c in m for c in "wax+?") and path.name not in OPEN_ALLOWED:
                bad.append(f"{where} open(..., {m!r}) writes outside atomic_path")
    return bad


def test_every_writer_is_atomic():
    """No module except files.py creates a file other than through atomic_path/atomic_write_*
    (this keeps holding as new modules land: it scans every module of the package)."""
    bad = [v for p in MODULES if p.name != "files.py" for v in _writer_violations(p)]
    assert bad == []


def test_static_audit_catches_a_direct_write(tmp_path):
    """The audit above can fail: a direct write is flagged, an atomic one is not."""
    p = tmp_path / "mod.py"
    p.write_text(textwrap.dedent("""
        def bad(ds, fig, path):
            ds.to_netcdf(path)
            fig.savefig(path)
            path.write_text("x")
            with open(path, "w") as f:
                f.write("x")
        def good(ds, path):
            with atomic_path(path) as tmp:
                ds.to_netcdf(tmp)
                tmp.write_text("x")
    """))
    bad = _writer_violations(p)
    assert len(bad) == 4 and all(":3 " in b or ":4 " in b or ":5 " in b or ":6 " in b for b in bad)


#: modules and calls that would execute or unpickle data
FORBIDDEN_IMPORTS = {"pickle", "cPickle", "_pickle", "marshal", "shelve", "dill", "cloudpickle",
                     "joblib", "yaml", "jsonpickle"}
FORBIDDEN_CALLS = {"eval", "exec", "compile", "__import__", "read_pickle", "literal_eval"}


def test_no_eval_no_pickle_anywhere():
    bad = []
    for p in MODULES:
        tree = ast.parse(p.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                bad += [f"{p.name}: import {a.name}" for a in node.names
                        if a.name.split(".")[0] in FORBIDDEN_IMPORTS]
            elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in FORBIDDEN_IMPORTS:
                bad.append(f"{p.name}: from {node.module} import")
            elif isinstance(node, ast.Call):
                f = node.func
                name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
                if name in FORBIDDEN_CALLS:
                    bad.append(f"{p.name}:{node.lineno} {name}()")
                for k in node.keywords:
                    if k.arg == "allow_pickle" and not (isinstance(k.value, ast.Constant)
                                                        and k.value.value is False):
                        bad.append(f"{p.name}:{node.lineno} allow_pickle")
    assert bad == []


def test_config_is_parsed_with_tomllib_as_data(tmp_path):
    src = (SRC / "models" / "parameters.py").read_text()
    assert "tomllib.loads" in src
    cfg = tmp_path / "c.toml"
    marker = tmp_path / "pwned"
    cfg.write_text(f'[string]\ninertia_bit = "__import__(\'pathlib\').Path({str(marker)!r}).touch()"\n')
    from stickslip.models.parameters import Parameters
    with pytest.raises(InputError, match="string.inertia_bit must be a finite number"):
        Parameters.from_toml(cfg)
    assert not marker.exists()


# --- each writer, crashed at the rename, leaves no file under the target's name ----------------
@pytest.fixture(scope="module")
def run():
    return simulate(100.0, 245.0, settings=SimSettings(duration=4.0), sample_interval=0.05)


def _writers(run, tmp_path):
    from stickslip.plotting.figures import plot_bit_rock
    from stickslip.core.results import runs_to_csv
    w = {"csv": lambda p: runs_to_csv([run], p),
         "png": lambda p: run.plot(p),
         "bit_rock_png": lambda p: plot_bit_rock(stickslip.models.parameters.Parameters().bit_rock, path=p)}
    try:
        from stickslip.sweeps.maps import run_map
        m = run_map("imposed", [60.0, 100.0], [200.0], settings=SimSettings(duration=4.0),
                    progress=False)
        w["netcdf"] = lambda p: m.save(p)
        w["map_png"] = lambda p: m.plot(p)
    except ImportError:
        pass
    try:
        from stickslip.sweeps.checkpoint import Checkpoint

        def ckpt(p):
            c = Checkpoint(p, "f" * 64, 4)
            try:
                c.add(0, {"sss": 0.5, "status": "ok"})
                c.save()
            finally:
                c.close()
        w["checkpoint"] = ckpt
    except ImportError:
        pass
    return w


def test_every_writer_survives_a_crash_at_the_rename(run, tmp_path, monkeypatch):
    import matplotlib.pyplot as plt
    real_replace = os.replace
    writers = _writers(run, tmp_path)
    for name, write in writers.items():
        folder = tmp_path / name
        folder.mkdir()
        ext = "png" if name.endswith("png") else name  # a figure's extension is its format
        target = folder / f"out.{ext}"
        write(target)  # works normally
        assert target.stat().st_size > 0
        good = target.read_bytes()

        def crash(*a):
            raise OSError(5, "Input/output error")
        monkeypatch.setattr(files.os, "replace", crash)
        with pytest.raises(OSError):
            write(target)
        monkeypatch.setattr(files.os, "replace", real_replace)
        assert target.read_bytes() == good, name  # the old, complete file is untouched
        fresh = folder / f"new.{ext}"
        monkeypatch.setattr(files.os, "replace", crash)
        with pytest.raises(OSError):
            write(fresh)
        monkeypatch.setattr(files.os, "replace", real_replace)
        assert not fresh.exists(), name
        assert leftovers(folder) == [], name
    plt.close("all")
    assert {"csv", "png"} <= set(writers)


# --- concurrent writers --------------------------------------------------------------------------
HAMMER = textwrap.dedent("""
    import sys
    from stickslip.files import atomic_write_bytes
    path, tag, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    payload = bytes([tag]) * 300_000 + b"END"
    for _ in range(n):
        atomic_write_bytes(path, payload)
""")


def test_concurrent_writers_never_expose_a_partial_file(tmp_path):
    """Two processes rewrite one path 150 times each while this process keeps reading it:
    every read is one writer's complete payload, never a mix or a truncated file."""
    target = tmp_path / "shared.bin"
    procs = [subprocess.Popen([sys.executable, "-c", HAMMER, str(target), str(tag), "150"])
             for tag in (1, 2)]
    seen = set()
    reads = 0
    while any(p.poll() is None for p in procs) or reads == 0:
        try:
            data = target.read_bytes()
        except FileNotFoundError:
            continue
        reads += 1
        assert len(data) == 300_003 and data.endswith(b"END"), len(data)
        assert data[:300_000] in (b"\x01" * 300_000, b"\x02" * 300_000)
        seen.add(data[0])
    assert [p.wait() for p in procs] == [0, 0]
    assert reads > 10
    assert leftovers(tmp_path) == []


def _csv_rows(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def _png_complete(path):
    data = Path(path).read_bytes()
    assert data.startswith(PNG_SIGNATURE)
    assert data[-12:] == b"\x00\x00\x00\x00IEND\xaeB`\x82"  # the closing chunk is there
    import matplotlib.image as mpimg
    assert mpimg.imread(path).ndim == 3


def test_two_cli_runs_into_the_same_outputs(tmp_path):
    """Two `stickslip simulate` runs writing the same CSV and PNG at the same time: each file
    afterwards is one run's complete output (last writer wins), parseable and consistent."""
    csv_path, png_path = tmp_path / "same.csv", tmp_path / "same.png"
    # compile (or load) the kernel here first: two processes compiling at once race on
    # numba's on-disk cache, which is not what this test is about
    simulate(60.0, 245.0, settings=SimSettings(duration=1.0), record=False)
    procs = [subprocess.Popen(CMD + ["simulate", "--rpm", rpm, "--duration", "20",
                                     "--csv", str(csv_path), "--plot", str(png_path)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for rpm in ("60", "140")]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    rows = _csv_rows(csv_path)
    assert rows[0][:3] == ["t_s", "rpm_ref", "wob_ref_kN"]
    body = np.array(rows[1:], dtype=float)
    assert body.shape == (2001, len(rows[0]))  # 20 s at 0.01 s, both ends: complete
    assert len(set(body[:, 1])) == 1 and body[0, 1] in (60.0, 140.0)
    np.testing.assert_allclose(body[:, 0], np.linspace(0, 20, 2001), rtol=0, atol=1e-9)
    _png_complete(png_path)
    assert leftovers(tmp_path) == []


def test_batch_csv_round_trip(tmp_path):
    """The CSV holds exactly the recorded series (units in the names), one block per run."""
    from stickslip.core.results import runs_to_csv
    b = simulate_batch([60.0, 140.0], [245.0, 245.0], settings=SimSettings(duration=3.0),
                       record=True, sample_interval=0.1)
    runs_to_csv(list(b), tmp_path / "b.csv")
    rows = _csv_rows(tmp_path / "b.csv")
    body = np.array(rows[1:], dtype=float)
    assert body.shape[0] == 2 * b.t.size
    for i, r in enumerate(b):
        blk = body[i * b.t.size:(i + 1) * b.t.size]
        np.testing.assert_allclose(blk[:, 0], r.t, rtol=1e-8)
        np.testing.assert_allclose(blk[:, rows[0].index("bit_speed_rpm")],
                                   r.series["bit_speed"] * 30 / np.pi, rtol=1e-8, atol=1e-12)
