"""``dualdob simulate fleet`` and ``dualdob fleet run`` on a real LocalCluster of 2 worker processes.

Covered: the lot and its manifest (seeds, truth, reproducibility); planted outliers found and no
others; a run killed mid-way (SIGKILL of the command) that resumes without redoing or losing a
finished unit; a corrupt unit file (that unit fails with its reason, the others pass, exit 1);
bad input folders and options (one line, exit 2, nothing written); an unreachable --scheduler
(one line, exit 2, within the stated --connect-timeout); and that no other command imports dask.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from .conftest import run_cli_inprocess as cli

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def scheduler():
    """A LocalCluster of 2 worker processes shared by the tests that pass --scheduler."""
    from distributed import LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                           host="127.0.0.1", silence_logs=50)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


def _csv(path: Path) -> dict:
    import csv

    with open(path, newline="") as fh:
        return {row["unit"]: row for row in csv.DictReader(fh)}


def _records_round_trip(out: Path) -> None:
    """Every unit.json of ``out`` loads as a UnitRecord and re-serialises to the same bytes (the writer's layout)."""
    from dualdob.fleet.record import UnitRecord

    paths = sorted(out.glob("*/unit.json"))
    assert paths
    for p in paths:
        text = p.read_text(encoding="utf-8")
        assert json.dumps(UnitRecord.from_json(json.loads(text)).to_json(), indent=2, allow_nan=False) + "\n" == text, p


def _lot(folder: Path, n: int, *extra: str) -> dict:
    r = cli("simulate", "fleet", "--units", str(n), "-o", str(folder), "--seed", "11", "--quiet", *extra)
    assert r.returncode == 0, r.stderr
    return json.loads((folder / "manifest.json").read_text())


def test_simulate_fleet_manifest_seeds_and_truth(tmp_path):
    man = _lot(tmp_path / "a", 3, "--outlier", "loose-mirror:1")
    assert [u["name"] for u in man["units"]] == ["unit-0000", "unit-0001", "unit-0002"]
    assert [u["outlier"] for u in man["units"]] == [None, "loose-mirror", None]
    nom = man["nominal"]
    for u in man["units"]:
        with h5py.File(tmp_path / "a" / u["file"], "r") as f:
            t = f["truth"].attrs
            assert t["unit"] == u["name"] and t["seed"] == u["noise_seed"]
            for k in ("Ka", "wn", "xi", "Ta"):     # the simulation's own factoring of its Ga = the manifest's draw
                assert t[k] == pytest.approx(u[k], rel=1e-9)
    assert man["units"][1]["Ka"] / nom["Ka"] < 0.7          # Ka x 0.6 on a 3 % spread
    # unit k is the same unit whatever the lot size; the same seed gives the same data
    man2 = _lot(tmp_path / "b", 2)
    assert man2["units"][0] == man["units"][0]
    with h5py.File(tmp_path / "a" / "unit-0000.h5") as fa, h5py.File(tmp_path / "b" / "unit-0000.h5") as fb:
        assert np.array_equal(fa["acceleration/output"][()], fb["acceleration/output"][()])
    # a non-empty output folder and an unknown defect are refused
    assert cli("simulate", "fleet", "--units", "2", "-o", str(tmp_path / "a")).returncode == 2
    r = cli("simulate", "fleet", "--units", "2", "-o", str(tmp_path / "c"), "--outlier", "bent-shaft")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "c").exists()


def test_identify_only_finds_the_planted_outliers_and_no_other(tmp_path, scheduler):
    man = _lot(tmp_path / "sw", 14, "--outlier", "cracked-flexure:3", "--outlier", "loose-mirror:9")
    r = cli("fleet", "run", str(tmp_path / "sw"), "-o", str(tmp_path / "out"), "--identify-only",
            "--scheduler", scheduler, "--quiet")
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((tmp_path / "out" / "outliers.json").read_text())
    planted = sorted(u["name"] for u in man["units"] if u["outlier"])
    assert planted == ["unit-0003", "unit-0009"]
    assert sorted(rep["outliers"]) == planted
    rows = _csv(tmp_path / "out" / "fleet.csv")
    assert {u: row["outlier"] for u, row in rows.items()} == {u["name"]: ("1" if u["outlier"] else "0")
                                                             for u in man["units"]}
    # identification against the simulation's ground truth (short fleet sweep: 12 + 8 steps)
    for u in man["units"]:
        row = rows[u["name"]]
        assert row["status"] == "passed"
        # 10x the rms relative error measured over these 14 units (each its own noise seed): Ka 0.26 %,
        # wn 0.12 %, xi 0.09 % (xi kept at 2 %); the largest single errors 0.91 %, 0.46 %, 0.26 %
        for k, tol in (("Ka", 0.03), ("wn", 0.0125), ("xi", 0.02)):
            assert float(row[k]) == pytest.approx(u[k], rel=tol), (u["name"], k)
    assert "outliers (d^2 >" in r.stdout and "unit-0003, unit-0009" in r.stdout
    _records_round_trip(tmp_path / "out")


def test_killed_run_resumes_and_a_corrupt_unit_fails_alone(tmp_path, scheduler):
    sw, out = tmp_path / "sw", tmp_path / "out"
    _lot(sw, 4)
    (sw / "unit-bad.h5").write_bytes((sw / "unit-0000.h5").read_bytes()[:4000])    # truncated on the way
    cmd = [sys.executable, "-m", "dualdob", "fleet", "run", str(sw), "-o", str(out), "--workers", "2",
           "--starts", "1", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        done = [p for p in out.glob("unit-0*/unit.json")]
        if done:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    finished = {p.parent.name: (p.stat().st_mtime_ns, p.stat().st_ino) for p in out.glob("*/unit.json")
                if json.loads(p.read_text())["status"] == "passed"}
    assert finished and len(finished) < 4
    # resume (on the shared cluster this time)
    r = cli("fleet", "run", str(sw), "-o", str(out), "--starts", "1", "--scheduler", scheduler, "--quiet")
    assert r.returncode == 1, r.stdout + r.stderr          # the corrupt unit failed, the others passed
    assert f"{len(finished)} already complete" in r.stdout
    for name, (mtime, ino) in finished.items():             # not redone, not lost
        st = (out / name / "unit.json").stat()
        assert (st.st_mtime_ns, st.st_ino) == (mtime, ino)
    for i in range(4):
        rec = json.loads((out / f"unit-{i:04d}" / "unit.json").read_text())
        assert rec["status"] == "passed"
        for f in ("model.json", "design.json", "dualdob_coeffs.h"):
            assert (out / f"unit-{i:04d}" / f).stat().st_size > 0
        from dualdob.designfile import load_design
        from dualdob.modelfile import load_model

        load_model(out / f"unit-{i:04d}" / "model.json")
        load_design(out / f"unit-{i:04d}" / "design.json")
    bad = json.loads((out / "unit-bad" / "unit.json").read_text())
    assert bad["status"] == "failed" and bad["reason"].startswith("read: ") and "\n" not in bad["reason"]
    assert "not a readable HDF5 file" in bad["reason"] and str(sw) in bad["reason"]
    assert "failed unit-bad: read:" in r.stdout
    rows = _csv(out / "fleet.csv")
    assert sorted(rows) == ["unit-0000", "unit-0001", "unit-0002", "unit-0003", "unit-bad"]
    assert rows["unit-bad"]["status"] == "failed" and rows["unit-bad"]["reason"] == bad["reason"]
    assert all(float(rows[f"unit-{i:04d}"]["band_average_db"]) < 0 for i in range(4))
    for i in range(4):   # the Gp columns of the form each unit was fitted in (auto: resonant here), with intervals
        gp = json.loads((out / f"unit-{i:04d}" / "model.json").read_text())["Gp"]["params"]
        for k, p in gp.items():
            if k in ("T1", "T2", "wv", "xv"):
                row = rows[f"unit-{i:04d}"]
                assert float(row[f"Gp_{k}"]) == pytest.approx(p["value"], rel=1e-5)   # the CSV keeps 6 digits
                assert float(row[f"Gp_{k}_lo"]) < float(row[f"Gp_{k}"]) < float(row[f"Gp_{k}_hi"])
    html = (out / "fleet.html").read_text()
    assert html.count("data:image/png;base64,") >= 3 and "unit-bad" in html
    # the atomic writes left no temporary file behind, even in the killed run
    assert not [p for p in out.rglob(".*") if p.is_file()]
    _records_round_trip(out)
    _shared_design_checks(out, tmp_path)


@pytest.mark.parametrize("case", ["missing", "file", "empty", "no-sweeps", "mixed", "mixed-version", "duplicate", "inside",
                                  "unwritable", "workers", "band"])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, case):
    from dualdob.sweepfile import read_sweep, write_sweep

    src, out = tmp_path / "sw", tmp_path / "out"
    src.mkdir()
    args = []
    if case == "missing":
        src.rmdir()
    elif case == "file":
        src.rmdir()
        src.write_text("x")
    elif case == "no-sweeps":
        (src / "unit-1.csv").write_text("1,2\n3,4\n")
    elif case in ("mixed", "mixed-version", "duplicate", "inside", "unwritable", "workers", "band"):
        from dualdob.fleet.lot import simulate_lot
        from dualdob.platform import load_platform

        simulate_lot(load_platform(), src, 1, seed=1)
        if case == "mixed":
            with h5py.File(src / "unit-9.h5", "w") as f:
                f.attrs["schema"] = "acme.rig"
        if case == "mixed-version":
            write_sweep(src / "unit-0001.h5", read_sweep(src / "unit-0000.h5"))
            with h5py.File(src / "unit-0001.h5", "r+") as f:
                f.attrs["version"] = 2
        if case == "duplicate":
            (src / "line-b").mkdir()
            write_sweep(src / "line-b" / "UNIT-0000.h5", read_sweep(src / "unit-0000.h5"))
        if case == "inside":
            out = src / "fleet"
        if case == "unwritable":
            (tmp_path / "afile").write_text("x")
            out = tmp_path / "afile" / "fleet"
        if case == "workers":
            args = ["--workers", "0"]
        if case == "band":
            args = ["--band", "20-1Hz"]
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    r = cli("fleet", "run", str(src), "-o", str(out), *args)
    assert r.returncode == 2, (case, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dualdob: error: ") and "Traceback" not in r.stderr
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before, "something was written"
    expect = {"missing": "no such folder", "file": "not a folder", "empty": "empty", "no-sweeps": "no sweep files",
              "mixed": "mixed schemas", "mixed-version": "mixed schemas", "duplicate": "duplicate unit name",
              "inside": "inside the input folder",
              "unwritable": "cannot write", "workers": "--workers", "band": "--band"}[case]
    assert expect in lines[0]


def test_unreachable_scheduler_one_line_within_the_timeout(tmp_path):
    from dualdob.fleet.lot import simulate_lot
    from dualdob.platform import load_platform

    (tmp_path / "sw").mkdir()
    simulate_lot(load_platform(), tmp_path / "sw", 1, seed=2)
    # a port on this machine where nothing listens (bound, then closed)
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    t0 = time.monotonic()
    r = cli("fleet", "run", str(tmp_path / "sw"), "-o", str(tmp_path / "out"), "--scheduler",
            f"tcp://127.0.0.1:{port}", "--connect-timeout", "2s")
    elapsed = time.monotonic() - t0
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "no Dask scheduler answered within 2 s" in lines[0]
    assert elapsed < 2 + 10            # the stated timeout, plus importing distributed on a loaded machine
    assert not (tmp_path / "out").exists()


def test_other_commands_do_not_import_dask():
    code = ("import sys\n"
            "from dualdob.cli.main import main\n"
            "for argv in (['tune', '--help'], ['simulate', 'fleet', '--help'], ['fleet', 'run', '--help'], ['--help']):\n"
            "    try:\n"
            "        main(argv)\n"
            "    except SystemExit:\n"
            "        pass\n"
            "import dualdob.fleet, dualdob.fleet.lot, dualdob.fleet.unit, dualdob.fleet.summary, dualdob.fleet.inputs\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed'))\n"
            "assert not bad, bad\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_a_unit_is_deterministic_and_equals_the_single_unit_commands(tmp_path):
    """run_unit twice gives the same model and design; both are what `identify` + `tune --model` write."""
    from dualdob.fleet.lot import simulate_lot
    from dualdob.fleet.record import UnitOptions
    from dualdob.fleet.unit import UnitTask, run_unit
    from dualdob.platform import load_platform
    from dualdob.tuning import RunOptions

    (tmp_path / "sw").mkdir()
    simulate_lot(load_platform(), tmp_path / "sw", 1, seed=4)
    f = tmp_path / "sw" / "unit-0000.h5"
    opts = UnitOptions(run=RunOptions(starts=1, budget_s=60.0), verify_freqs_hz=(1.0,), verify_duration_s=5.0,
                       formats=("f32",))
    task = UnitTask("unit-0000", f.name, str(f), f.read_bytes(), b"", "", opts, "h")
    a, b = run_unit(task), run_unit(task)
    assert a.status == b.status == "passed", a.reason
    assert a.record.identified == b.record.identified and a.record.tuned.design == b.record.tuned.design
    assert a.files["dualdob_coeffs.h"] == b.files["dualdob_coeffs.h"]
    assert cli("identify", str(f), "--gp-form", "auto", "-o", str(tmp_path / "model.json")).returncode == 0
    assert cli("tune", "--model", str(tmp_path / "model.json"), "--starts", "1", "-o",
               str(tmp_path / "design.json")).returncode == 0
    m1, m2 = json.loads((tmp_path / "model.json").read_text()), json.loads(a.files["model.json"])
    assert m1["Ga"]["params"] == m2["Ga"]["params"] and m1["Gp"]["params"] == m2["Gp"]["params"]
    d1, d2 = json.loads((tmp_path / "design.json").read_text()), json.loads(a.files["design.json"])
    for k in ("Cfa", "Cfp"):
        assert d1[k]["num"] == d2[k]["num"] and d1[k]["den"] == d2[k]["den"]


def _shared_design_checks(out: Path, tmp_path: Path) -> None:
    """`tune --fleet` on a finished fleet folder: every unit in the robust set, stable on each (independent check)."""
    import dualdob.app.api as dd
    from dualdob.designfile import load_design
    from dualdob.modelfile import load_model
    from dualdob.platform import load_platform
    from dualdob.tuning.designio import resolve_models

    r = cli("tune", "--fleet", str(out), "-o", str(tmp_path / "shared.json"), "--starts", "1")
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads((tmp_path / "shared.json").read_text())
    fl = doc["fleet"]
    names = sorted([fl["nominal_unit"], *fl["robust_set_units"]])
    assert names == [f"unit-{i:04d}" for i in range(4)]
    assert [e["unit"] for e in fl["excluded"]] == ["unit-bad"] and "not identified" in fl["excluded"][0]["reason"]
    assert doc["constraints"]["small gain Cfp (robust set)"]["value"] <= 0.8 + 1e-6
    assert "the shared design costs" in r.stdout and (out / "shared_design.csv").is_file()
    shared = load_design(tmp_path / "shared.json")
    P = load_platform()
    for row in fl["units"]:
        m = load_model(out / row["unit"] / "model.json")
        an = dd.analyze(shared, platform=resolve_models(P, m).platform, freqs_hz=[1.0, 10.0])
        # exact multi-rate verdict and the small-gain certificate, on the unit's own identified plant
        assert an.multirate.stable and row["shared"]["stable"]
        assert an.small_gain_max < 1.0 and an.small_gain_acc_max < 1.0
        assert row["cost_band_db"] == pytest.approx(row["shared"]["band_average_db"] - row["own"]["band_average_db"])


@pytest.mark.parametrize("address", ["foo", "http://127.0.0.1:8786", "tcp://"])
def test_malformed_scheduler_address_one_line(tmp_path, address):
    from dualdob.fleet.lot import simulate_lot
    from dualdob.platform import load_platform

    (tmp_path / "sw").mkdir()
    simulate_lot(load_platform(), tmp_path / "sw", 1, seed=2)
    r = cli("fleet", "run", str(tmp_path / "sw"), "-o", str(tmp_path / "out"), "--scheduler", address)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "not a scheduler address" in lines[0] and not (tmp_path / "out").exists()


def test_rewriting_a_unit_removes_a_killed_runs_temporaries(tmp_path):
    """A run killed inside an atomic write leaves ``.<name>.<random>`` in the unit's folder; the
    run that writes the unit again removes it, and only it."""
    from dualdob.fleet.record import UnitRecord
    from dualdob.fleet.runner import write_outcome
    from dualdob.fleet.unit import UnitOutcome

    folder = tmp_path / "unit-0000"
    folder.mkdir()
    (folder / ".model.json.1z_i9kre.json").write_text("{")     # what SIGKILL left
    (folder / ".unit.json.abc.json").write_text("{")
    (folder / "notes.txt").write_text("the user's")
    write_outcome(tmp_path, UnitOutcome("unit-0000", "passed", "", {"model.json": "{}"}, UnitRecord(status="passed")))
    assert sorted(p.name for p in folder.iterdir()) == ["model.json", "notes.txt", "unit.json"]
