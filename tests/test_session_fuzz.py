"""Fuzz (issue 29): mutated sessions through ``read_session`` and ``forearm-sim estimate``.

A session of the virtual subject (11 MVCs, 32 quick releases at two efforts, 4 stretches:
estimated in about 0.3 s; written with a manifest, as `forearm-sim subject` writes it) is
copied as it is or mutated the ways a lab's files go wrong:
``trials.csv`` and trial files truncated at any byte, columns and rows duplicated or
dropped, cells made empty, NaN, huge or not numbers, units swapped (N mm, radians, ms),
a byte-order mark, CRLF line ends, trial paths that are missing, outside the folder, a
folder, or links (to another trial's file, to /dev/zero, dangling).

The property: ``read_session`` returns a session or raises an InputFileError naming a
file of the session; ``estimate`` (``forearm_sim.cli.main``, in-process) exits 0 with a
result (diagnostics.csv listing every trial) or 2 with a message naming the session or an
option; no other exception, no example over its deadline, and no input file changed
(every file's bytes and every link's target hashed before and after). Half of the
estimates write beside the session; the others give ``--out`` a spelling that overlaps it
(``.`` run inside the session, the session itself, a folder inside it, ``session/..``, a
link to it), which must exit 2 naming ``--out`` as holding or lying inside what the run
reads, before any work: an ``--out`` beside the session could never change it, so that
alone would not test the property.

``SESSION_FUZZ_EXAMPLES`` sets the examples per test (default 40, twice that for the
estimate's: about 30 s here with the session's recording).
"""

from __future__ import annotations

import contextlib
import csv
import datetime
import hashlib
import io
import os
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from forearm_sim.cli import main
from forearm_sim.errors import InputFileError
from forearm_sim.experiments import subject
from forearm_sim.io.output import run_output
from forearm_sim.io.session import read_session

EXAMPLES = int(os.environ.get("SESSION_FUZZ_EXAMPLES", "40"))
KEEP = (
    "mvc_",
    "qr_0.25Nm_10deg",
    "qr_0.25Nm_30deg",
    "qr_0.75Nm_10deg",
    "qr_0.75Nm_30deg",
    "st_0.25Nm_03deg_stretch_1",
    "st_0.25Nm_03deg_release_1",
    "st_1.25Nm_03deg_stretch_1",
    "st_1.25Nm_03deg_release_1",
)
BAD_CELLS = ["", " ", "nan", "inf", "-inf", "1e308", "-1e308", "abc", "1,5", '"0.5"', "0x10"]


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """The small session, checked to estimate (rc 0), which also warms the imports up. It
    is written as `forearm-sim subject --out` writes, with a complete manifest: the tool
    would take such a folder for its own results and replace it, were --out not checked
    against the run's inputs (the issue's `estimate S --out S`)."""
    full = tmp_path_factory.mktemp("full")
    subject.write_session(full, seed=2)
    small = tmp_path_factory.mktemp("small") / "s"
    with run_output(small, command="forearm-sim subject (the fuzz's small session)") as d:
        lines = (full / "trials.csv").read_text().splitlines()
        kept = [s for s in lines[2:] if s.startswith(KEEP)]
        (d / "trials.csv").write_text("\n".join([*lines[:2], *kept]) + "\n")
        for s in kept:
            shutil.copy(full / s.split(",")[1], d)
    assert (small / "manifest.json").is_file()
    rc, err = _estimate(small, tmp_path_factory.mktemp("warm") / "out")
    assert rc == 0, err
    return small


def _estimate(folder, out, *, cwd: Path | None = None) -> tuple[int, str]:
    err = io.StringIO()
    with (
        contextlib.redirect_stderr(err),
        contextlib.redirect_stdout(io.StringIO()),
        contextlib.chdir(cwd) if cwd is not None else contextlib.nullcontext(),
    ):
        try:
            rc = main(["estimate", str(folder), "--out", str(out), "--bootstrap", "0"])
        except SystemExit as exc:  # argparse's own refusals
            rc = exc.code
    return rc, err.getvalue()


def _fingerprint(folder: Path) -> dict[str, str]:
    """Every entry of the session: a file's SHA-256, a link's target (never followed: a
    link may lead to /dev/zero)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_symlink():
            out[str(p)] = "link " + os.readlink(p)
        elif p.is_file():
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[str(p)] = "folder"
    return out


# --- Mutations: each takes (folder, data drawn) and edits the copy in place -------------------


def _lines(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8", errors="replace").splitlines()


def _write(path: Path, lines: list[str]) -> None:
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _trial_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.glob("*_*.csv") if not p.is_symlink())


def truncate(path: Path, draw) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: draw(st.integers(0, max(len(data) - 1, 0)))])


def duplicate_column(path: Path, draw) -> None:
    lines = _lines(path)
    header = next((i for i, s in enumerate(lines) if s and not s.startswith("#")), None)
    if header is None:
        return
    j = draw(st.integers(0, 20))
    out = []
    for i, s in enumerate(lines):
        cells = s.split(",")
        if i >= header and s and not s.startswith("#"):
            s = f"{s},{cells[j % len(cells)]}"
        out.append(s)
    _write(path, out)


def duplicate_or_drop_row(path: Path, draw) -> None:
    lines = _lines(path)
    if len(lines) < 2:
        return
    i = draw(st.integers(1, len(lines) - 1))
    if draw(st.booleans()):
        lines.insert(i, lines[i])
    else:
        del lines[i]
    _write(path, lines)


def bad_cell(path: Path, draw) -> None:
    lines = _lines(path)
    if len(lines) < 2:
        return
    i = draw(st.integers(1, len(lines) - 1))
    cells = lines[i].split(",")
    cells[draw(st.integers(0, len(cells) - 1))] = draw(st.sampled_from(BAD_CELLS))
    lines[i] = ",".join(cells)
    _write(path, lines)


def scale_column(path: Path, draw) -> None:
    """Units swapped: a column times 1000, 0.001, 100 or pi/180 (every row)."""
    lines = _lines(path)
    factor = draw(st.sampled_from([1e3, 1e-3, 100.0, 0.017453292519943295, -1.0]))
    j = draw(st.integers(0, 11))
    out = []
    for s in lines:
        cells = s.split(",")
        try:
            cells[j % len(cells)] = repr(float(cells[j % len(cells)]) * factor)
        except ValueError:
            pass
        out.append(",".join(cells))
    _write(path, out)


def bom_and_crlf(path: Path, draw) -> None:
    text = path.read_text(encoding="utf-8", errors="replace")
    if draw(st.booleans()):
        text = "\ufeff" + text
    if draw(st.booleans()):
        text = text.replace("\n", "\r\n")
    path.write_text(text, encoding="utf-8", newline="")


def repoint(folder: Path, draw) -> None:
    """A row's file cell: missing, outside, absolute, empty, a folder, another trial's file
    by another path, or a link (to another trial's file, /dev/zero, nowhere, a folder)."""
    index = folder / "trials.csv"
    lines = _lines(index)
    rows = [i for i, s in enumerate(lines) if s and not s.startswith(("#", "trial,"))]
    if not rows:
        return
    i = draw(st.sampled_from(rows))
    other = lines[draw(st.sampled_from(rows))].split(",")[1:2] or ["x.csv"]
    kind = draw(
        st.sampled_from(
            [
                "missing",
                "outside",
                "absolute",
                "empty",
                "folder",
                "dot",
                "link",
                "devzero",
                "dangling",
                "linkdir",
            ]
        )  # fmt: skip
    )
    link = folder / f"link_{kind}.csv"
    name = {
        "missing": "nothing.csv",
        "outside": "../outside.csv",
        "absolute": str(folder / other[0]),
        "empty": "",
        "folder": "sub",
        "dot": f"./{other[0]}",
    }.get(kind, link.name)
    if kind == "folder":
        (folder / "sub").mkdir(exist_ok=True)
    elif kind in ("link", "devzero", "dangling", "linkdir") and not os.path.lexists(link):
        target = {"link": folder / other[0], "devzero": Path("/dev/zero"),
                  "dangling": folder / "gone.csv", "linkdir": folder}[kind]  # fmt: skip
        link.symlink_to(target)
    cells = lines[i].split(",")
    if len(cells) > 1:
        cells[1] = name
    lines[i] = ",".join(cells)
    _write(index, lines)


FILE_OPS = [truncate, duplicate_column, duplicate_or_drop_row, bad_cell, scale_column, bom_and_crlf]


@st.composite
def mutated(draw, base: Path) -> tuple[Path, dict, list[str]]:
    """A mutated copy of ``base`` in a fresh temporary folder, its fingerprint and the ops."""
    root = Path(tempfile.mkdtemp(prefix="session-fuzz-"))
    folder = root / "s"
    shutil.copytree(base, folder)
    done = []
    for _ in range(draw(st.integers(0, 3))):  # 0: the session as written, manifest valid
        target = draw(st.sampled_from(["index", "trial", "trial", "repoint"]))
        if target == "repoint":
            repoint(folder, draw)
            done.append("repoint")
            continue
        op = draw(st.sampled_from(FILE_OPS))
        files = _trial_files(folder)
        path = (
            folder / "trials.csv"
            if target == "index" or not files
            else draw(st.sampled_from(files))
        )
        op(path, draw)
        done.append(f"{op.__name__}({path.name})")
    return folder, _fingerprint(folder), done


FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=datetime.timedelta(seconds=20),  # an estimate of this session takes < 1 s
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

# Half of the estimate's examples overlap --out with the session (refused at once): twice
# the examples keep as many estimates beside it.
FUZZ_OUT = settings(FUZZ, max_examples=2 * EXAMPLES)


def _names_the_session(message: str, folder: Path) -> bool:
    return str(folder) in message


@FUZZ
@given(data=st.data())
def test_read_session_returns_or_names_a_file_of_the_session(base, data):
    folder, before, ops = data.draw(mutated(base))
    try:
        try:
            session = read_session(folder)
        except InputFileError as exc:
            assert _names_the_session(str(exc), folder), (ops, str(exc))
        else:
            assert session.trials, ops
        assert _fingerprint(folder) == before, ops
    finally:
        shutil.rmtree(folder.parent)


# --out spellings that hold or lie inside the session (the issue's `estimate S --out S`
# and `cd S; estimate . --out .` deleted the whole session).
OVERLAPS = ("dot", "itself", "inside", "parent", "link")


def _out(folder: Path, case: str) -> tuple[str, str, Path | None]:
    """(SESSION, --out, the working folder) as ``case`` spells them."""
    root = folder.parent
    if case == "link":
        (root / "link").symlink_to(folder, target_is_directory=True)
    return {
        "sibling": (str(folder), str(root / "out"), None),
        "dot": (".", ".", folder),
        "itself": (str(folder), str(folder), None),
        "inside": (str(folder), str(folder / "x"), None),
        "parent": (str(folder), f"{folder}/..", None),
        "link": (str(folder), str(root / "link"), None),
    }[case]


@FUZZ_OUT
@given(data=st.data())
def test_estimate_exits_0_or_2_naming_the_place_and_changes_no_input(base, data):
    folder, before, ops = data.draw(mutated(base))
    case = data.draw(st.one_of(st.just("sibling"), st.sampled_from(OVERLAPS)), label="out")
    session, given, cwd = _out(folder, case)
    out = folder.parent / "out"
    try:
        rc, err = _estimate(session, given, cwd=cwd)
        assert "Traceback" not in err, (ops, case, err)
        assert _fingerprint(folder) == before, (ops, case, rc, err)
        if case != "sibling":
            assert rc == 2, (ops, case, rc, err)
            assert f"{given}: " in err and "which this run reads" in err, (ops, case, err)
            return
        assert rc in (0, 2), (ops, rc, err)
        if rc == 2:
            assert _names_the_session(err, folder) or "--" in err, (ops, err)
            assert not out.exists(), ops
        else:
            with open(out / "diagnostics.csv", newline="") as f:
                listed = [r["trial"] for r in csv.DictReader(f)]
            assert listed == [t.name for t in read_session(folder).trials], ops
        assert _fingerprint(folder) == before, ops
    finally:
        shutil.rmtree(folder.parent)
