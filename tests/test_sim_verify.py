"""dualdob verify: Table 1 orderings (DESIGN.md §3), JSON shape, bad input, progress bar."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from dualdob.cli.main import main
from dualdob.errors import UnstableDesignError
from dualdob.platform import Design
from dualdob.sim.progress import progress_reporter
from dualdob.sim.verify import verify


@pytest.fixture(scope="module")
def paper_json(tmp_path_factory):
    """``dualdob verify --paper --json`` (noise on, default amplitude), 12 s runs."""
    import contextlib

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        main(["verify", "--paper", "--json", "--duration", "12", "--quiet"])
    return json.loads(buf.getvalue())


def test_paper_table1_orderings(paper_json):
    """DESIGN.md §3: Dual < NO at 1, 2, 3, 10 Hz; Dual < ACC at 1, 2, 3; ACC < NO at 10 Hz;
    ACC > NO at 2 and 3 Hz (RMS; the peaks too for the Dual comparisons)."""
    rows = {r["freq_hz"]: r for r in paper_json["rows"]}
    assert sorted(rows) == [1.0, 2.0, 3.0, 10.0]
    for f in (1.0, 2.0, 3.0, 10.0):
        assert rows[f]["rms"]["dual_dob"] < rows[f]["rms"]["no_dob"]
        assert rows[f]["peak"]["dual_dob"] < rows[f]["peak"]["no_dob"]
    for f in (1.0, 2.0, 3.0):
        assert rows[f]["rms"]["dual_dob"] < rows[f]["rms"]["acc_dob"]
    assert rows[10.0]["rms"]["acc_dob"] < rows[10.0]["rms"]["no_dob"]
    for f in (2.0, 3.0):
        assert rows[f]["rms"]["acc_dob"] > rows[f]["rms"]["no_dob"]
    s = paper_json["settings"]
    assert s["amplitude_rad"] == 0.01 and s["noise"] is True and s["seed"] == 0
    assert set(rows[1.0]["rms"]) == set(rows[1.0]["peak"]) == {"no_dob", "acc_dob", "dual_dob"}


def test_noise_free_rms_is_amplitude_times_gain(platform):
    """Noise off, the RMS of a settled sinusoidal error is |E| A / sqrt(2) (loop algebra), 0.5 dB."""
    from dualdob.loops.algebra import LoopBlocks, loop_response

    d = platform.design("paper")
    res = verify(platform, d, [3.0], amplitude=1e-3, duration_s=10.0, noise=False, seed=0)
    lr = loop_response(LoopBlocks.from_platform(platform, d), [2 * np.pi * 3.0])
    for key, E in (("no_dob", lr.E0), ("acc_dob", lr.Eacc), ("dual_dob", lr.Edual)):
        ratio = res.rows[0].rms[key] / (abs(E[0]) * 1e-3 / np.sqrt(2))
        assert abs(20 * np.log10(ratio)) < 0.5


def test_same_seed_same_result(platform):
    d = platform.design("paper")
    a = verify(platform, d, [2.0], amplitude=1e-3, duration_s=2.0, seed=4).to_json()
    b = verify(platform, d, [2.0], amplitude=1e-3, duration_s=2.0, seed=4).to_json()
    c = verify(platform, d, [2.0], amplitude=1e-3, duration_s=2.0, seed=5).to_json()
    assert a == b and a["rows"] != c["rows"]


def test_unstable_design_refused(platform, tmp_path, capsys):
    d = platform.design("paper")
    bad = Design(name="x60", Cfa=d.Cfa, Cfp=d.Cfp * 60.0)
    with pytest.raises(UnstableDesignError, match="unstable dual_dob"):
        verify(platform, bad, [1.0], amplitude=1e-3, duration_s=1.0)
    p = tmp_path / "design.json"
    p.write_text(json.dumps({"schema": "dualdob.design", "version": 1, "Cfa": d.Cfa.to_dict(),
                             "Cfp": {"num": list(map(float, d.Cfp.num * 60)), "den": list(map(float, d.Cfp.den))}}))
    with pytest.raises(SystemExit) as ei:
        main(["verify", str(p), "--quiet", "--plot", str(tmp_path / "e.png")])
    err = capsys.readouterr().err.strip()
    assert ei.value.code == 2 and len(err.splitlines()) == 1 and "unstable" in err
    assert sorted(x.name for x in tmp_path.iterdir()) == ["design.json"]


@pytest.mark.parametrize("args,needle", [
    (["--paper", "--amplitude", "0"], "--amplitude"),
    (["--paper", "--duration", "-1"], "--duration"),
    (["--paper", "--freqs", "1,3000"], "--freqs"),
    (["missing.json"], "not found"),
    (["--paper", "--plot", "/nonexistent/e.png"], "--plot"),
])
def test_verify_bad_input(args, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as ei:
        main(["verify", "--quiet", *args])
    err = capsys.readouterr().err.strip()
    assert ei.value.code == 2 and len(err.splitlines()) == 1 and needle in err
    assert list(tmp_path.iterdir()) == []


def test_verify_discrete_f64_and_plot(tmp_path, capsys):
    png = tmp_path / "errors.png"
    main(["verify", "--paper", "--discrete", "--format", "f64", "--freqs", "2,10", "--duration", "2",
          "--plot", str(png), "--quiet"])
    out = capsys.readouterr().out
    assert "Dual-DOB" in out and png.stat().st_size > 1000


def test_progress_bar_only_on_tty(monkeypatch):
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    for tty, quiet, expect in ((True, False, True), (True, True, False), (False, False, False)):
        buf = Tty() if tty else io.StringIO()
        monkeypatch.setattr("sys.stderr", buf)
        with progress_reporter(10, "x", quiet=quiet, min_s=0.0) as adv:
            for _ in range(10):
                adv(1)
        assert ("x" in buf.getvalue()) is expect
