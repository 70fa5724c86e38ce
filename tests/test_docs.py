"""Docstring examples are executed so they cannot go stale."""

import doctest
import importlib
import pathlib
import pkgutil
import re
import shlex
import subprocess
import sys
import textwrap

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


# --- Every code block of the README and the docs pages runs as written (issue 21) ---------

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^( *)```(bash|python)\n(.*?)^\1```", re.M | re.S)


def code_blocks(page):
    """(language, code) of each ``bash``/``python`` block of a page, dedented."""
    return [(m.group(2), textwrap.dedent(m.group(3))) for m in FENCE.finditer(page.read_text())]


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_every_code_block_of_the_docs_runs(page, tmp_path, monkeypatch, capsys):
    """Shell blocks line by line (``forearm-sim`` in-process, ``python`` in a subprocess)
    and Python blocks executed, in a fresh folder for each page, in order. The install
    lines at the README's top are CI's own command (.ci/run runs them)."""
    from conftest import cli_in_process

    blocks = code_blocks(page)
    monkeypatch.chdir(tmp_path)
    for language, code in blocks:
        if language == "python":
            exec(compile(code, f"{page.name} python block", "exec"), {"__name__": "__docs__"})
            continue
        for line in code.splitlines():
            if not line.strip() or line.lstrip().startswith("#") or line.startswith("pip install"):
                continue
            command = shlex.split(line, comments=True)
            if command[0] == "forearm-sim":
                rc, err = cli_in_process(capsys, *command[1:])
                assert rc == 0, (page.name, line, err)
            elif command[0] == "python":
                subprocess.run([sys.executable, *command[1:]], check=True, cwd=tmp_path)
            else:
                raise AssertionError(f"{page.name}: a shell line the test cannot run: {line!r}")


def test_the_readme_leads():
    """A front door: the two commands first, at most ~150 lines, every docs page linked."""
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 150
    assert text.splitlines()[4].startswith('pip install ".[test]"')
    for page in (ROOT / "docs").glob("*.md"):
        assert f"docs/{page.name}" in text, page.name
