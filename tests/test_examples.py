"""The ``Example:`` sections of the public API's docstrings run as written."""

import doctest
import importlib

import pytest

MODULES = [
    "fieldcount.table",
    "fieldcount.timeutil",
    "fieldcount.track.tracker",
    "fieldcount.detect.canopy",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    mod = importlib.import_module(name)
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no example"
    assert result.failed == 0
