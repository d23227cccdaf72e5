"""The walk a new user takes: tune reads the model just identified, a wrong file is
named as what it is, -v shows the stages with timings, -vv shows dualdob's own lines only.

Each bad input: one line on stderr naming the item and the fix, exit status 2, no output file.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from .conftest import run_cli_inprocess as run_cli


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A model.json, a design.json, a sweep.h5 and a PNG, as the pipeline writes them."""
    from dualdob.modelfile import write_model
    from dualdob.platform import load_platform
    from dualdob.tuning import synthetic_model_file

    d = tmp_path_factory.mktemp("walk")
    p = load_platform()
    write_model(d / "model.json", synthetic_model_file(p, seed=1))
    r = run_cli("simulate", "sweep", "-o", str(d / "sweep.h5"), "--excitation", "chirp", "--duration", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    r = run_cli("tune", "--model", "platform", "-o", str(d / "design.json"), "--starts", "1",
                "--plot", str(d / "fit.png"))
    assert r.returncode == 0, r.stderr
    return d


def _one_line_exit_2(r, *needles):
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("dualdob: error: "), r.stderr
    assert "Traceback" not in r.stderr
    for n in needles:
        assert n in r.stderr, (n, r.stderr)


def test_tune_without_model_json_says_what_to_do(tmp_path, monkeypatch):
    from dualdob.cli.cmd_tune import NO_MODEL_MESSAGE

    monkeypatch.chdir(tmp_path)
    r = run_cli("tune", "--band", "1-20Hz")
    _one_line_exit_2(r)
    assert r.stderr == f"dualdob: error: {NO_MODEL_MESSAGE}\n"
    assert NO_MODEL_MESSAGE == ("no model.json here: run `dualdob identify sweep.h5` first, or pass --model platform "
                                "to tune on the platform file's own models")
    assert list(tmp_path.iterdir()) == []


def test_tune_reads_model_json_by_default_and_says_so(files, tmp_path, monkeypatch):
    import shutil

    shutil.copy(files / "model.json", tmp_path / "model.json")
    monkeypatch.chdir(tmp_path)
    r = run_cli("tune", "--band", "1Hz-20Hz", "--starts", "1")
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0].startswith("models: ./model.json (identified; the default --model")
    doc = json.loads((tmp_path / "design.json").read_text())
    assert doc["inputs"]["model"] == "model.json"
    # the models tuned on are the file's, not the platform's: Ga~ of the design is model.json's
    m = json.loads((tmp_path / "model.json").read_text())
    assert doc["models"]["Ga"]["den"] == pytest.approx(m["Ga"]["den"], rel=1e-12)
    # --model platform stays explicit and says so
    r = run_cli("tune", "--model", "platform", "--starts", "1", "-o", "p.json")
    assert r.returncode == 0 and r.stdout.splitlines()[0] == "models: the platform file's own (--model platform)"


@pytest.mark.parametrize("args,needles", [
    # a sweep passed as a model is named as a sweep, not decoded as text ("'utf-8' codec can't decode ...")
    (["tune", "--model", "{d}/sweep.h5"], ["sweep.h5 is a dualdob sweep file (HDF5)", "`dualdob identify` takes it"]),
    (["tune", "--model", "{d}/design.json"], ["is a dualdob design", "`dualdob verify`"]),
    (["tune", "--model", "{d}/fit.png"], ["is an image", "--plot"]),
    (["verify", "{d}/model.json"], ["is a dualdob model", "`dualdob tune --model`"]),
    (["verify", "{d}/sweep.h5"], ["is a dualdob sweep file", "`dualdob identify`"]),
    (["export", "{d}/model.json"], ["is a dualdob model", "not an input of export"]),
    (["export", "{d}/fit.png"], ["is an image"]),
    (["analyze", "--design", "{d}/sweep.h5"], ["is a dualdob sweep file", "not an input of analyze --design"]),
    (["analyze", "--design", "{d}/model.json"], ["is a dualdob model"]),
    (["report", "--design", "{d}/model.json"], ["is a dualdob model", "report --design"]),
    (["report", "--model", "{d}/design.json"], ["is a dualdob design", "report --model"]),
    (["report", "--sweep", "{d}/model.json"], ["is a dualdob model"]),
    (["report", "--model", "{d}/nope.json"], ["no such file"]),
])
def test_wrong_file_named_as_what_it_is(files, tmp_path, monkeypatch, args, needles):
    monkeypatch.chdir(tmp_path)
    argv = [a.format(d=files) for a in args]
    out = tmp_path / "out.x"
    if argv[0] in ("tune", "report"):
        argv += ["-o", str(out)]
    elif argv[0] == "export":
        argv += ["-o", str(out)]
    r = run_cli(*argv)
    _one_line_exit_2(r, *needles)
    assert list(tmp_path.iterdir()) == [], "an output file was written"


def test_verbose_shows_the_stages_with_timings(files, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for args, stage in ((["tune", "--model", "platform", "--starts", "1"], "tune: search"),
                        (["export", "--paper"], "export: discretise"),
                        (["analyze", "--freqs", "1"], "analyze: loop algebra"),
                        (["verify", "--paper", "--freqs", "10", "--duration", "1", "--quiet"], "verify: simulate"),
                        (["report", "--dir", str(files), "-o", "r.html"], "report: verdict")):
        r = run_cli("-v", *args)
        assert r.returncode == 0, r.stderr
        lines = [ln for ln in r.stderr.splitlines() if stage in ln]
        assert len(lines) == 2 and lines[1].split(": done in ")[1].split(" s")[0].replace(".", "").isdigit(), r.stderr
    r = run_cli("export", "--paper")       # without -v nothing of it
    assert r.returncode == 0 and "export: discretise" not in r.stderr


def test_vv_shows_dualdob_debug_lines_only(tmp_path):
    """A fresh process (matplotlib builds its font list and h5py registers converters there, both
    logging at DEBUG): -vv must show none of the libraries' lines, and dualdob's own."""
    code = ("import logging, sys; from dualdob.cli.main import main; "
            "logging.getLogger('dualdob.probe').debug('probe line'); sys.argv = ['dualdob'] + sys.argv[1:]; main()")
    r = subprocess.run([sys.executable, "-c", code, "-vv", "simulate", "sweep", "-o", str(tmp_path / "s.h5"),
                        "--excitation", "chirp", "--duration", "1", "--quiet"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r2 = subprocess.run([sys.executable, "-m", "dualdob", "-vv", "analyze", "--freqs", "1", "--plot",
                         str(tmp_path / "a.png")], capture_output=True, text=True)
    assert r2.returncode == 0, r2.stderr
    err = r.stderr + r2.stderr
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines and all(ln.startswith("dualdob: ") for ln in lines), err
    assert not any(k in err for k in ("matplotlib", "font_manager", "h5py", "findfont", "PIL")), err
    assert "simulate: simulate the two experiments" in err and "analyze: loop algebra" in err


def test_warnings_are_one_line_without_paths(tmp_path, monkeypatch):
    """A DualdobWarning raised inside a command reaches stderr as ``dualdob: warning: ...``, one
    line, without the raising module's path and source line (Python's default form)."""
    import contextlib
    import io
    import warnings

    import dualdob.tuning.optimize as optimize
    from dualdob.cli.main import _show_warning
    from dualdob.errors import DualdobWarning

    check = optimize.stage_check

    def warning_check(*a, **k):   # a warning from inside the tuner, as the certificate stage raises its own
        warnings.warn("tune: a warning from inside the search", DualdobWarning, stacklevel=2)
        return check(*a, **k)

    monkeypatch.setattr(optimize, "stage_check", warning_check)
    r = run_cli("tune", "--model", "platform", "-o", str(tmp_path / "d.json"), "--starts", "1")
    assert r.returncode == 0, r.stderr
    assert "dualdob: warning: tune: a warning from inside the search" in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert lines and all(ln.startswith("dualdob: warning: tune: ") for ln in lines), r.stderr
    assert ".py:" not in r.stderr and "stage_certify" not in r.stderr
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        _show_warning(DualdobWarning("Ta not identifiable"), DualdobWarning, "/x/fit.py", 3)
        _show_warning(RuntimeWarning("overflow"), RuntimeWarning, "/x/fit.py", 3)
    assert err.getvalue() == "dualdob: warning: Ta not identifiable\ndualdob: warning: RuntimeWarning: overflow\n"
    assert warnings.showwarning is not _show_warning   # main() restores Python's own on return
