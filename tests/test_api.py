"""The package's top-level API (issue 21): muscles by name, changed by name, the pieces."""

import subprocess
import sys
import tempfile

import pytest

import forearm_sim as fs
from forearm_sim.muscle.musculotendon import Musculotendon


def test_a_muscle_by_name_is_a_musculotendon_and_with_changes_takes_it():
    m = fs.muscle("fpl")
    assert isinstance(m, Musculotendon)
    changed = fs.with_changes(m, {"hill_b": 0.25}, relative=True)
    assert changed.params.hill_b == pytest.approx(0.375, rel=1e-12)
    assert fs.muscle("ecrb", changes={"hill_a": 100.0}).params.hill_a == 100.0


def test_with_changes_refuses_bare_parameters_saying_what_to_pass():
    with pytest.raises(TypeError, match=r"takes a Musculotendon \(forearm_sim.muscle\(name\)"):
        fs.with_changes(fs.muscle("fpl").params, {"hill_b": 0.5})


def test_an_unknown_muscle_lists_the_registered_ones():
    with pytest.raises(ValueError, match="unknown muscle 'fdp'; choose one of fpl, ecrb"):
        fs.muscle("fdp")


def test_every_public_name_resolves_and_dir_lists_them():
    for name in fs.__all__:
        assert getattr(fs, name) is not None, name
    assert set(fs.__all__) <= set(dir(fs))
    assert fs.models.load_thumb().njnt == 1
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        fs.nonsense  # noqa: B018


def test_importing_the_package_imports_no_numba_or_mujoco():
    code = (
        "import sys, forearm_sim; print(sorted(m for m in ('numba', 'mujoco') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tempfile.gettempdir()
    )
    assert out.stdout.strip() == "[]", out
