"""Shared fixtures: the reference platform and perturbed variants of it."""

from __future__ import annotations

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


def run_cli_inprocess(*args: str) -> CliResult:
    """Run ``dualdob ARGS`` in this process (fast: no interpreter start-up, no re-imports).

    Exit status and streams are those a shell would see: ``main`` converts input errors to
    one stderr line and ``SystemExit(2)``.
    """
    import contextlib
    import io

    from dualdob.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(list(args))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return CliResult(code, out.getvalue(), err.getvalue())


@pytest.fixture
def cli():
    """``cli("analyze", "--json")`` -> CliResult (in-process)."""
    return run_cli_inprocess
