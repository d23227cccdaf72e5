"""Shared fixtures: the reference platform and perturbed variants of it, the in-process CLI runner,
and the session's expensive artefacts that several test files read (the default tune, one demo
run, the gimbal's sweep and model): each made once, used read only (copy before writing)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

# Reproducible property tests: the same examples on every run and machine (no flaky CI).
settings.register_profile("dualdob", derandomize=True, deadline=None, database=None)
settings.load_profile("dualdob")

from dualdob.lti import Rational
from dualdob.platform import Platform, load_platform


def ga_form(Ka: float, wn: float, xi: float, Ta: float) -> Rational:
    """The paper's form Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))."""
    den = np.polymul([1 / wn**2, 2 * xi / wn, 1.0], [Ta, 1.0])
    return Rational(np.array([Ka, 0.0, 0.0]), den)


@pytest.fixture(scope="session")
def platform() -> Platform:
    return load_platform()


@pytest.fixture(scope="session")
def default_tune(platform):
    """The default tune of the reference platform (``TuneSpec()``, 4 starts): a TuneRun shared read only."""
    from dualdob.tuning import RunOptions, TuneSpec, tune_compensators

    return tune_compensators(platform, TuneSpec(), options=RunOptions(starts=4))


@pytest.fixture(scope="session")
def mismatched(platform: Platform) -> Platform:
    """Reference platform whose true plant differs from the model (Ka +10 %, wn -5 %, xi +20 %)."""
    # Eq. 34 in the paper's form: Ka = 3.439/1720, wn = sqrt(1720/1.01...) etc. are not needed;
    # perturb the true plant directly in that form around the fitted values.
    Ka, wn, xi, Ta = 3.439 / 1720 * 1.1, 41.5 * 0.95, 0.35 * 1.2, 0.00035
    return platform.with_changes(Ga=ga_form(Ka, wn, xi, Ta))


class CliResult:
    """Outcome of an in-process ``dualdob`` invocation."""

    def __init__(self, returncode: int, stdout: str, stderr: str) -> None:
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def run_cli_inprocess(*args: str, cwd: Path | str | None = None) -> CliResult:
    """Run ``dualdob ARGS`` in this process (fast: no interpreter start-up, no re-imports), in the
    folder ``cwd`` (default: the current one).

    Exit status and streams are those a shell would see: ``main`` converts input errors to
    one stderr line and ``SystemExit(2)``.
    """
    import contextlib
    import io

    from dualdob.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    code = 0
    here = contextlib.chdir(cwd) if cwd is not None else contextlib.nullcontext()
    with here, contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(list(args))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return CliResult(code, out.getvalue(), err.getvalue())


@pytest.fixture
def cli():
    """``cli("analyze", "--json")`` -> CliResult (in-process)."""
    return run_cli_inprocess


class DemoOutput:
    """One ``dualdob demo`` run on the reference platform (seed 0, band 1-20 Hz) and what it printed.

    ``folder`` holds every file the demo wrote; ``text`` is the command's summary (``-o folder
    --quiet``), ``json`` its ``--json`` summary of the same run. Shared by the whole session:
    read it, never write into ``folder`` (copy it first).
    """

    #: The arguments of the run, after ``demo -o FOLDER``.
    ARGS = ("--quiet",)

    def __init__(self, folder, text: CliResult, json: CliResult) -> None:
        self.folder, self.text, self.json = folder, text, json


@pytest.fixture(scope="session")
def demo_output(tmp_path_factory) -> DemoOutput:
    """The demo pipeline run once for the session (the report's tests and the README's figures).

    The pipeline (``dualdob.app.demo.run_demo``) runs once, under ``dualdob demo -o DIR
    --quiet``; the ``--json`` summary is then the same command printing that run again: the
    command is called a second time with ``run_demo`` answering with the run just made (for
    the same platform, folder, seed and band only), so both summaries are the command's own
    printout of one run.
    """
    import dualdob.cli.cmd_demo as demo  # the command calls the run_demo it imported

    out = tmp_path_factory.mktemp("demo")
    made: list = []
    real = demo.run_demo

    def record(platform, out_dir, **kw):
        run = real(platform, out_dir, **kw)
        made.append((platform.source, str(out_dir), kw.get("seed"), kw.get("band_hz"), run))
        return run

    def replay(platform, out_dir, **kw):
        src, folder, seed, band, run = made[0]
        assert (platform.source, str(out_dir), kw.get("seed"), kw.get("band_hz")) == (src, folder, seed, band)
        return run

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(demo, "run_demo", record)
        text = run_cli_inprocess("demo", "-o", str(out), *DemoOutput.ARGS)
        assert text.returncode == 0, text.stderr
        assert len(made) == 1
        mp.setattr(demo, "run_demo", replay)
        js = run_cli_inprocess("demo", "-o", str(out), *DemoOutput.ARGS, "--json")
        assert js.returncode == 0, js.stderr
    return DemoOutput(out, text, js)


class GimbalIdentified:
    """``dualdob simulate sweep`` and ``dualdob identify --ga-form auto`` on the bundled gimbal platform.

    ``sweep`` and ``model`` are the two files (read only: copy them where a test writes beside
    them), ``identify`` what the identify command printed.
    """

    def __init__(self, sweep, model, identify: CliResult) -> None:
        self.sweep, self.model, self.identify = sweep, model, identify


@pytest.fixture(scope="session")
def gimbal_identified(tmp_path_factory) -> GimbalIdentified:
    """The gimbal's simulated sweep (default ranges, seed 0) and its model (``--ga-form auto``),
    each made once by the command a user types (the chain test and the auto-form test)."""
    from dualdob.platform import reference_platform_path

    gimbal = reference_platform_path().with_name("gimbal_platform.toml")
    d = tmp_path_factory.mktemp("gimbal")
    sweep, model = d / "sweep.h5", d / "model.json"
    r = run_cli_inprocess("simulate", "sweep", "--platform", str(gimbal), "--quiet", "-o", str(sweep))
    assert r.returncode == 0, r.stderr
    ident = run_cli_inprocess("identify", str(sweep), "--platform", str(gimbal), "--ga-form", "auto", "-o", str(model))
    assert ident.returncode == 0, ident.stderr
    return GimbalIdentified(sweep, model, ident)
