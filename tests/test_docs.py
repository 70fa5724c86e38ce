"""Docstring examples are executed so they cannot go stale."""

import doctest
import importlib
import pkgutil

import pytest

import forearm_sim

MODULES = [m.name for m in pkgutil.walk_packages(forearm_sim.__path__, "forearm_sim.")
           if not m.name.endswith("cli")]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
