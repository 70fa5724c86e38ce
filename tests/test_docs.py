"""Docstring examples are executed so they cannot go stale."""

import doctest
import importlib
import pkgutil

import pytest

import forearm_sim

MODULES = [
    m.name
    for m in pkgutil.walk_packages(forearm_sim.__path__, "forearm_sim.")
    if not m.name.endswith("cli")
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0


def test_every_subpackage_is_installed():
    """A subpackage missing from pyproject's package list would vanish from the wheel."""
    import pathlib

    source = pathlib.Path(__file__).resolve().parents[1] / "forearm_sim"
    listed = {
        m.name for m in pkgutil.walk_packages(forearm_sim.__path__, "forearm_sim.") if m.ispkg
    }
    for init in source.glob("*/__init__.py"):
        assert f"forearm_sim.{init.parent.name}" in listed, init.parent.name
