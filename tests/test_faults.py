"""Faults a fault-injection trial found, each with the trial's own input.

Every case ends in one line on stderr naming the item and the fix, exit status 2 (1 only where
the command's contract says so: a fleet with failed units), no traceback, no warning line and
no output file, whole or partial. Covered: a ``--scheduler`` address where a silent or an HTTP
peer listens (both started and stopped here, on 127.0.0.1, bounded in time); ``export`` of a
design whose stored verdict says stable while the loop is not; a model with Ka = 1e300, with
negative damping, with params that disagree with num/den; a full disk (a 64 KiB tmpfs where
mounting is permitted, and always a simulated ENOSPC); a PSD file with a UTF-8 byte-order mark;
swapped experiments in a fleet unit; a CSV with decimal commas and semicolons; an FRF line of
0+0j; fs = 1e12 in a sweep file; a band below the model's data.
"""

from __future__ import annotations

import contextlib
import errno
import http.server
import json
import os
import subprocess
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from .conftest import run_cli_inprocess as cli


def _one_line(r, code: int = 2, *needles: str) -> str:
    """The single stderr line of a refused command (no traceback, no warning lines)."""
    assert r.returncode == code, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dualdob: error: "), r.stderr
    assert "Traceback" not in r.stderr and "warning" not in r.stderr.lower()
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def _files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture(scope="module")
def platform():
    from dualdob.platform import load_platform

    return load_platform()


@pytest.fixture(scope="module")
def model_doc(platform, tmp_path_factory):
    """model.json (as written) of the reference plant, its FRF measured over 1-1000 Hz."""
    from dualdob.loops.algebra import frequency_grid
    from dualdob.modelfile import write_model
    from dualdob.tuning import synthetic_model_file

    p = tmp_path_factory.mktemp("model") / "model.json"
    write_model(p, synthetic_model_file(platform, seed=3, freqs_hz=frequency_grid(1.0, 1000.0, 120)))
    return json.loads(p.read_text())


@pytest.fixture(scope="module")
def sweep_path(platform, tmp_path_factory):
    """A stepped-sine sweep.h5 of both experiments (fewer, shorter steps than the default)."""
    from dualdob.sim import sweep_experiments
    from dualdob.sweepfile import write_sweep

    p = tmp_path_factory.mktemp("sweep") / "sweep.h5"
    write_sweep(p, sweep_experiments(platform, seed=4, accel_steps=10, velocity_steps=8, duration_s=4.0))
    return p


def _write(path: Path, doc: dict) -> Path:
    path.write_text(json.dumps(doc))
    return path


# -- 1. fleet run --scheduler at an address where something else listens ------------------------

@contextlib.contextmanager
def _serving(server):
    t = threading.Thread(target=server.serve_forever, daemon=True)
    t.start()
    try:
        yield f"tcp://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        t.join(5)


class _HTTPReplyHandler(http.server.BaseHTTPRequestHandler):
    """Answers every connection at once with an HTTP error reply, before any request arrives."""

    def handle(self) -> None:
        self.wfile.write(b"HTTP/1.0 400 Bad Request\r\nContent-Type: text/html\r\nContent-Length: 11\r\n\r\nBad Request")
        self.wfile.flush()
        time.sleep(1.0)       # keep the connection open while the client reads


class _QuietHTTPServer(http.server.ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request, client_address) -> None:   # a client hanging up is not news here
        pass


class _SilentHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


@pytest.mark.parametrize("peer", ["silent", "http"])
def test_scheduler_handshake_bounded_by_connect_timeout(tmp_path, platform, peer):
    from dualdob.fleet.lot import simulate_lot

    (tmp_path / "sweeps").mkdir()
    simulate_lot(platform, tmp_path / "sweeps", 1, seed=2)
    # the trial's peers: `python3 -m http.server --bind 127.0.0.1` (it waits for a request line and says
    # nothing to Dask's handshake), and one that replies in HTTP at once; on a free port, not 18787,
    # so that parallel runs of the suite do not collide
    handler = _SilentHandler if peer == "silent" else _HTTPReplyHandler
    with _serving(_QuietHTTPServer(("127.0.0.1", 0), handler)) as address:
        t0 = time.monotonic()
        r = cli("fleet", "run", str(tmp_path / "sweeps"), "-o", str(tmp_path / "f"), "--scheduler", address,
                "--connect-timeout", "3s")
        elapsed = time.monotonic() - t0
    line = _one_line(r, 2, f"--scheduler {address}")
    assert ("no Dask handshake within 3 s" in line) if peer == "silent" else ("not with Dask's protocol" in line)
    assert elapsed < 3 + 10           # the stated timeout, plus importing distributed on a loaded machine
    assert not (tmp_path / "f").exists()


# -- 2. export checks the closed loop itself -----------------------------------------------------

@pytest.fixture(scope="module")
def design_doc(tmp_path_factory):
    """design.json as ``dualdob tune`` writes it (with its own ``stability`` verdict)."""
    p = tmp_path_factory.mktemp("design") / "design.json"
    r = cli("tune", "--model", "platform", "--starts", "1", "-o", str(p))
    assert r.returncode == 0, r.stderr
    return json.loads(p.read_text())


def test_export_refuses_what_verify_refuses_whatever_the_stored_verdict(tmp_path, design_doc, monkeypatch):
    doc = json.loads(json.dumps(design_doc))
    assert doc["stability"]["stable"] is True                       # the verdict export used to trust
    doc["Cfa"]["num"] = [50 * c for c in doc["Cfa"]["num"]]
    _write(tmp_path / "design.json", doc)
    monkeypatch.chdir(tmp_path)
    r_export = cli("export", "design.json", "-o", "dualdob_coeffs.h")
    r_verify = cli("verify", "design.json", "--quiet")
    line = _one_line(r_export, 2, "unstable acc_dob loop", "spectral radius", "retune")
    assert line == _one_line(r_verify, 2)                   # one check, called by both
    assert _files(tmp_path) == ["design.json"]
    # the design as tuned still exports
    _write(tmp_path / "design.json", design_doc)
    r = cli("export", "design.json", "-o", "dualdob_coeffs.h")
    assert r.returncode == 0 and (tmp_path / "dualdob_coeffs.h").exists(), r.stderr


# -- 3, 6, 7: models the tuner cannot design on, named as the model's fault ----------------------

def _ga_den(wn: float, xi: float, Ta: float) -> list[float]:
    return [float(c) for c in np.polymul([1 / wn**2, 2 * xi / wn, 1.0], [Ta, 1.0])]


@pytest.mark.parametrize("case", ["Ka=1e300", "negative damping", "negative xi in params only"])
def test_tune_refuses_the_model_not_the_options(tmp_path, model_doc, monkeypatch, case):
    doc = json.loads(json.dumps(model_doc))
    ga = doc["Ga"]
    pv = {k: v["value"] for k, v in ga["params"].items()}
    if case == "Ka=1e300":
        ga["params"]["Ka"]["value"] = 1e300
        ga["num"] = [1e300, 0.0, 0.0]
        needles = ("Ga's response reaches", "Ka = 1e+300", "check the units and the gain")
    elif case == "negative damping":
        ga["params"]["xi"]["value"] = -pv["xi"]
        ga["den"] = _ga_den(pv["wn"], -pv["xi"], pv["Ta"])
        needles = ("Ga is unstable", "negative damping", "identify it again")
    else:
        ga["params"]["xi"]["value"] = -pv["xi"]
        needles = ("Ga.params: wn = ", f"xi = {-pv['xi']:.6g}", "which num/den does not have", "make params and num/den agree")
    _write(tmp_path / "model.json", doc)
    monkeypatch.chdir(tmp_path)
    r = cli("tune", "--model", "model.json", "-o", "design.json")
    line = _one_line(r, 2, "model.json", *needles)
    assert "--small-gain-margin" not in line and "--robust" not in line
    assert _files(tmp_path) == ["model.json"]


def test_params_checked_against_num_den_on_load(tmp_path, model_doc):
    """The loader's check: the trial's file, a file as written, and each named parameter moved."""
    from dualdob.errors import ModelFileError
    from dualdob.modelfile import load_model

    assert load_model(_write(tmp_path / "ok.json", model_doc)).Ga is not None
    for key, factor in (("Ka", 1.001), ("wn", 1.001), ("xi", 0.999), ("Ta", 1.01)):
        doc = json.loads(json.dumps(model_doc))
        doc["Ga"]["params"][key]["value"] *= factor
        with pytest.raises(ModelFileError, match=f"Ga.params.*{key}"):
            load_model(_write(tmp_path / f"{key}.json", doc))


# -- 4. disk full ----------------------------------------------------------------------------

def _refusals_leave_nothing(r, folder: Path, target: str, before: list[str]) -> None:
    _one_line(r, 2, f"cannot write {target}", "no space left on device (ENOSPC)", "free space there or write elsewhere")
    assert _files(folder) == before, "a file or a temporary was left"


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 64 KiB tmpfs filled to its last few KiB; skipped where mounting is not permitted."""
    mnt = tmp_path / "full"
    mnt.mkdir()
    try:
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True,
                           timeout=20)
    except (OSError, subprocess.SubprocessError) as exc:
        pytest.skip(f"cannot run mount: {exc}")
    if r.returncode != 0:
        pytest.skip(f"mount -t tmpfs not permitted here: {r.stderr.decode(errors='replace').strip()}")
    try:
        with open(mnt / "ballast", "wb") as fh:          # leave less room than any output needs
            with contextlib.suppress(OSError):
                fh.write(b"\0" * (60 * 1024))
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True, timeout=20)


def test_disk_full_on_a_small_tmpfs(small_tmpfs, tmp_path, model_doc, monkeypatch):
    src = tmp_path / "in"
    src.mkdir()
    frf = model_doc["Ga"]["frf"]
    (src / "frf.csv").write_text("freq_hz,re,im\n" + "".join(
        f"{f!r},{a!r},{b!r}\n" for f, a, b in zip(frf["freq_hz"], frf["re"], frf["im"])))
    monkeypatch.chdir(tmp_path)
    before = _files(small_tmpfs)
    for args, target in ((["simulate", "sweep", "--excitation", "chirp", "--duration", "1", "--quiet"], "full/sweep.h5"),
                         (["identify", "--frf", "in/frf.csv"], "full/model.json"),
                         (["export", "--paper"], "full/dualdob_coeffs.h")):
        r = cli(*args, "-o", target)
        _refusals_leave_nothing(r, small_tmpfs, target, before)


def test_disk_full_simulated(tmp_path, model_doc, monkeypatch):
    """ENOSPC from the writes themselves (always runs): part of the bytes land, then the disk is full."""
    _write(tmp_path / "model.json", model_doc)
    frf = model_doc["Ga"]["frf"]
    (tmp_path / "frf.csv").write_text("freq_hz,re,im\n" + "".join(
        f"{f!r},{a!r},{b!r}\n" for f, a, b in zip(frf["freq_hz"], frf["re"], frf["im"])))
    out = tmp_path / "out"
    out.mkdir()
    monkeypatch.chdir(tmp_path)

    def filling(real):
        def write(self, data, *a, **k):
            if self.parent.name != "out":
                return real(self, data, *a, **k)
            real(self, data[: len(data) // 2], *a, **k)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return write

    monkeypatch.setattr(Path, "write_text", filling(Path.write_text))
    monkeypatch.setattr(Path, "write_bytes", filling(Path.write_bytes))
    for args, target in ((["identify", "--frf", "frf.csv"], "out/model.json"),
                         (["tune", "--model", "model.json", "--starts", "1"], "out/design.json"),
                         (["export", "--paper"], "out/dualdob_coeffs.h"),
                         (["simulate", "sweep", "--excitation", "chirp", "--duration", "1", "--quiet"], "out/sweep.h5")):
        r = cli(*args, "-o", target)
        _refusals_leave_nothing(r, out, target, [])


def test_storage_fault_outside_the_atomic_writer_and_internal_errors_are_one_line(tmp_path, monkeypatch):
    """The CLI's handler: a library's own write that meets a full disk is the same one line (exit
    2); an internal error whose message spans lines is one line too (exit 1)."""
    import dualdob.sweepfile

    @contextlib.contextmanager
    def library_write(target, **kw):
        raise OSError(errno.ENOSPC, "Can't close file (file write failed: time = now\n, errno = 28)", str(target))
        yield

    monkeypatch.setattr(dualdob.sweepfile, "atomic_path", library_write)
    target = str(tmp_path / "sweep.h5")
    r = cli("simulate", "sweep", "--excitation", "chirp", "--duration", "1", "--quiet", "-o", target)
    _one_line(r, 2, f"cannot write {target}: no space left on device (ENOSPC)")

    def broken(*a, **k):
        raise RuntimeError("first line\nsecond line")

    monkeypatch.setattr(dualdob.sweepfile, "atomic_path", broken)
    r = cli("simulate", "sweep", "--excitation", "chirp", "--duration", "1", "--quiet", "-o", target)
    assert r.returncode == 1 and r.stderr.count("\n") == 1, r.stderr
    assert "internal error: RuntimeError: first line second line" in r.stderr
    assert _files(tmp_path) == []


# -- 5. a PSD file with a UTF-8 byte-order mark -------------------------------------------------

def test_psd_file_with_a_byte_order_mark_is_read(tmp_path):
    from dualdob.psdfile import example_psd_path, read_psd

    plain = example_psd_path()
    bom = tmp_path / "base_rate.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    a, b = read_psd(plain), read_psd(bom)
    assert a.quantity == b.quantity and np.array_equal(a.freq_hz, b.freq_hz) and np.array_equal(a.psd, b.psd)
    r = cli("verify", "--paper", "--disturbance-psd", str(bom), "--duration", "0.2", "--runs", "1", "--quiet")
    assert r.returncode == 0 and r.stderr == "", r.stderr


# -- 6. a fleet unit with swapped experiments --------------------------------------------------

def test_fleet_unit_with_swapped_experiments_names_the_swap(tmp_path, sweep_path):
    from dualdob.fleet.record import UnitOptions
    from dualdob.fleet.unit import UnitTask, run_unit
    from dualdob.tuning import RunOptions

    swapped = tmp_path / "unit-0000.h5"
    swapped.write_bytes(sweep_path.read_bytes())
    with h5py.File(swapped, "r+") as f:
        f.move("acceleration", "tmp")
        f.move("velocity", "acceleration")
        f.move("tmp", "velocity")
    task = UnitTask("unit-0000", swapped.name, str(swapped), swapped.read_bytes(), b"", "",
                    UnitOptions(run=RunOptions(starts=1, budget_s=10.0), formats=("f32",), identify_only=True), "hash")
    out = run_unit(task)
    assert out.status == "failed"
    assert "look swapped" in out.reason and str(swapped) in out.reason and "band-ga" not in out.reason
    assert "band_ga" not in out.reason          # neither the flag nor the field: the band is not the cause
    r = cli("identify", str(swapped), "-o", str(tmp_path / "model.json"))
    _one_line(r, 2, "/acceleration", "look swapped", "rename them")
    assert not (tmp_path / "model.json").exists()


# -- 8, 9, 10: measurement files ----------------------------------------------------------------

def test_csv_with_decimal_commas_and_semicolons_says_the_fix(tmp_path, model_doc):
    frf = model_doc["Ga"]["frf"]
    p = tmp_path / "frf.csv"
    p.write_text("freq_hz;re;im\n" + "".join(f"{f:.6g};{a:.6g};{b:.6g}\n".replace(".", ",")
                                              for f, a, b in zip(frf["freq_hz"], frf["re"], frf["im"])))
    r = cli("identify", "--frf", str(p), "-o", str(tmp_path / "model.json"))
    _one_line(r, 2, "line 2, column 1", "decimal comma", "write decimal points", "'.' as the decimal separator")
    assert not (tmp_path / "model.json").exists()


def test_frf_line_of_zero_is_named_without_warnings(tmp_path, model_doc):
    frf = model_doc["Ga"]["frf"]
    re_, im = list(frf["re"]), list(frf["im"])
    re_[0] = im[0] = 0.0
    p = tmp_path / "frf.csv"
    p.write_text("freq_hz,re,im\n" + "".join(f"{f!r},{a!r},{b!r}\n" for f, a, b in zip(frf["freq_hz"], re_, im)))
    r = cli("identify", "--frf", str(p), "-o", str(tmp_path / "model.json"))
    _one_line(r, 2, f"0+0j at {frf['freq_hz'][0]:g} Hz", "remove those lines")
    assert "chi2" not in r.stderr and "units" not in r.stderr
    assert not (tmp_path / "model.json").exists()


def test_absurd_fs_in_a_sweep_file_is_named(tmp_path, sweep_path):
    p = tmp_path / "sweep.h5"
    p.write_bytes(sweep_path.read_bytes())
    with h5py.File(p, "r+") as f:
        f["acceleration"].attrs["fs"] = 1e12
    r = cli("identify", str(p), "-o", str(tmp_path / "model.json"))
    _one_line(r, 2, "fs = 1e+12 Hz", "no step window holds 2 whole periods", "check the group's fs attribute")
    assert not (tmp_path / "model.json").exists()


# -- 11. a band outside the model's data -------------------------------------------------------

def test_band_below_the_model_data_is_a_warning_naming_the_range(tmp_path, platform, model_doc, monkeypatch):
    from dualdob.modelfile import load_model
    from dualdob.tuning.designio import resolve_models

    _write(tmp_path / "model.json", model_doc)
    inputs = resolve_models(platform, str(tmp_path / "model.json"))
    assert inputs.data_range_hz["Ga"] == pytest.approx((1.0, 1000.0))
    assert inputs.band_outside_data((1.0, 20.0)) is None and inputs.band_outside_data((1.0, 1000.0)) is None
    assert load_model(tmp_path / "model.json").Gp.frf is None and "Gp" not in inputs.data_range_hz
    monkeypatch.chdir(tmp_path)
    r = cli("tune", "--model", "model.json", "--band", "0.001-1Hz", "--starts", "1", "-o", "design.json")
    assert r.returncode == 0, r.stderr
    warned = [ln for ln in r.stderr.splitlines() if "outside the data" in ln]
    assert len(warned) == 1 and "--band 0.001-1 Hz" in warned[0] and "Ga was measured over 1-1000 Hz" in warned[0]
    assert warned[0].startswith("dualdob: warning: ")
