"""Fuzz: muscle files a user could write or mangle, through the reader and the CLI.

The property: `forearm-sim isometric --muscle-file F --out OUT` exits 0 with a plausible
muscle that contracts (OUT written), or 2 with a message naming the file (or, where OUT
holds F, refusing OUT); never a traceback or a hang; and F is byte for byte as it was. Profiles as in test_io_fuzz (``HYPOTHESIS_PROFILE=long`` for a
soak run).
"""

from __future__ import annotations

import os
import re

from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from forearm_sim.io.muscle_file import read_muscle_file, write_muscle_file
from forearm_sim.muscle import plausibility
from forearm_sim.muscle.parameters import fpl
from conftest import cli_in_process

settings.register_profile(
    "ci", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
    HealthCheck.function_scoped_fixture]
)  # fmt: skip
settings.register_profile(
    "long", max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow,
    HealthCheck.function_scoped_fixture]
)  # fmt: skip
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

VALUES = [
    "0", "-1", "1e308", "1e-300", "nan", "inf", "-inf", '"161"', "true", "[1, 2]", "{}",
    "0x10", "1_000", "161.3e3", "0.1613", '"anchored"', '"line"', '"curve"', "",
]  # fmt: skip


@st.composite
def mangled(draw) -> bytes:
    """A muscle file after one to three edits: a value replaced, scaled (a unit slip) or
    made another type; a line dropped, repeated or cut; a byte-order mark, CRLF, or bytes
    that are not UTF-8."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "m.toml"
        write_muscle_file(path, fpl())
        lines = path.read_text().splitlines()
    for _ in range(draw(st.integers(1, 3))):
        values = [i for i, s in enumerate(lines) if s.startswith("value = ")]
        kind = draw(st.sampled_from(["value", "scale", "drop", "repeat", "cut", "unit"]))
        if kind == "value":
            i = draw(st.sampled_from(values))
            lines[i] = "value = " + draw(st.sampled_from(VALUES))
        elif kind == "scale":
            i = draw(st.sampled_from(values))
            try:
                v = float(lines[i].split("=", 1)[1])
            except ValueError:
                continue
            factor = draw(st.sampled_from([1e-3, 1e3, 1e-6, 1e6, -1.0, 10.0, 0.1, 2.0, 0.5]))
            lines[i] = f"value = {v * factor!r}"
        elif kind == "unit":
            units = [i for i, s in enumerate(lines) if s.startswith("unit = ")]
            i = draw(st.sampled_from(units))
            lines[i] = 'unit = "' + draw(st.sampled_from(["kN", "N/mm", "mm", "", "deg"])) + '"'
        elif kind == "drop":
            del lines[draw(st.integers(0, len(lines) - 1))]
        elif kind == "repeat":
            i = draw(st.integers(0, len(lines) - 1))
            lines.insert(i, lines[i])
        else:
            i = draw(st.integers(0, len(lines) - 1))
            lines[i] = lines[i][: draw(st.integers(0, max(0, len(lines[i]) - 1)))]
    text = "\n".join(lines) + "\n"
    text = draw(st.sampled_from([text, text.replace("\n", "\r\n")]))
    data = text.encode()
    prefix = draw(st.sampled_from([b"", b"", b"\xef\xbb\xbf", b"\xff\xfe"]))
    return prefix + data


@given(data=mangled(), out=st.sampled_from(["beside", "holds", "holds"]))
def test_fuzz_muscle_files(tmp_path_factory, capsys, data, out):
    """Through `isometric`, which writes: --out beside the file (the run goes ahead when
    the file holds a muscle) or the folder holding it (refused before any work)."""
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / "muscle.toml"
    path.write_bytes(data)
    target = folder / "o" if out == "beside" else folder
    rc, err = cli_in_process(
        capsys, "isometric", "--preset", "fast", "--muscle-file", path, "--out", target
    )
    event(f"rc {rc}, --out {out}")
    assert rc in (0, 2), err
    if out == "holds":
        assert rc == 2 and "muscle.toml, which this run reads" in err, err
    elif rc == 2:
        assert re.search(rf"{re.escape(str(path))}(, line \d+)?: ", err), err
    else:
        assert plausibility.problems(read_muscle_file(path)) == []
        assert (target / "summary.json").exists()
    assert path.read_bytes() == data


def test_fuzz_property_fails_on_a_reader_that_breaks(tmp_path, capsys, monkeypatch):
    """The property is not vacuous: a reader that raises something other than an input
    error (here inside the plausibility check) fails it."""
    import pytest

    from forearm_sim.io import muscle_file

    path = tmp_path / "m.toml"
    write_muscle_file(path, fpl())

    def broken(params):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(muscle_file.plausibility, "problems", broken)
    with pytest.raises(ZeroDivisionError):
        cli_in_process(capsys, "info", "--muscle-file", path)


def test_the_documented_ranges_are_the_code_s():
    """docs/muscle-files.md's table lists every range as plausibility.RANGES holds it."""
    from pathlib import Path

    doc = (Path(__file__).parents[1] / "docs" / "muscle-files.md").read_text()
    for name, r in plausibility.RANGES.items():
        assert f"| `{name}` | {r.low:g}–{r.high:g} {r.unit}" in doc, name
    assert f"≤ {plausibility.MAX_TENDON_STRESS_PA / 1e6:g} MPa" in doc
