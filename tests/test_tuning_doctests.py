"""The numpydoc Examples of the tuning modules run as doctests (they are cheap by design)."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["dualdob.loops.algebra", "dualdob.tuning.problem", "dualdob.tuning.screen", "dualdob.tuning.optimize",
           "dualdob.tuning.run", "dualdob.tuning.runoptions", "dualdob.tuning.goals", "dualdob.loops.noise",
           "dualdob.discretize", "dualdob.constraints", "dualdob.designdoc", "dualdob.errors"]


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    mod = importlib.import_module(name)
    res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert res.failed == 0, f"{res.failed} of {res.attempted} examples failed in {name}"
