"""Fuzz: malformed stimulation, stroke, motion and centroid files through the CLI.

The property, for every file a user could write and every state of the output folder:
either rc 0 and the folder holds exactly what its complete manifest lists, or rc 2, a
message naming the file or an option, no traceback, and the folder exactly as before.

Profiles: ``ci`` (default, a couple of minutes) and ``long`` (``HYPOTHESIS_PROFILE=long``,
for a local soak run). Runs are kept short by ``--max-duration 0.5``: longer traces take
the refusal path, which is itself a case under test.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io as pyio
import json
import math
import os
import tempfile
from importlib import resources
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from forearm_sim.cli import main

settings.register_profile(
    "ci", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "long", max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

BAD_CELLS = ["", "abc", "nan", "inf", "-inf", "1e308", "-1e308", "1,5", '"0.5"', " ", "0x10"]


def snapshot(folder: Path):
    if not folder.exists():
        return None
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


@st.composite
def out_state(draw, root: Path):
    """An output folder: absent, empty, an earlier run's (or one edited since), a user's
    own, one holding a folder named like an output; beside it, sometimes, folders of the
    user's named like a scratch or an old result (``siblings.json`` lists them)."""
    out = root / "out"
    kinds = ["absent", "ours", "empty", "absent", "ours", "foreign", "foreign-partial",
             "ours-edited", "output-named-folder"]  # fmt: skip
    kind = draw(st.sampled_from(kinds))
    if kind != "absent":
        out.mkdir()
    if kind in ("ours", "ours-edited"):
        (out / "summary.json").write_text('{"old": 1}')
        data = (out / "summary.json").read_bytes()
        files = {"summary.json": {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}}
        (out / "manifest.json").write_text(json.dumps({"complete": True, "files": files}))
        if kind == "ours-edited":
            (out / "summary.json").write_text('{"my": "edit"}')
    elif kind == "output-named-folder":
        (out / "summary.json").mkdir()
        (out / "summary.json" / "mine.txt").write_text("u")
    elif kind == "foreign":
        (out / draw(st.sampled_from(["report.md", "summary.json", "run.rrd"]))).write_text("u")
    elif kind == "foreign-partial":
        (out / ".partial").mkdir()
        (out / ".partial" / "mine.txt").write_text("u")
    siblings = draw(st.sampled_from([[]] * 4 + [[".out.tmp-mybackup"], [".out.old-mine"]]))
    for name in siblings:
        (root / name).mkdir()
        (root / name / "important.txt").write_text("keep")
    (root / "siblings.json").write_text(json.dumps(siblings))
    return out, kind


def number(x: float) -> str:
    return repr(float(x)) if math.isfinite(x) else str(x)


@st.composite
def table(draw, columns: dict):
    """CSV text: ``columns`` name -> strategy of a cell value given the row's time, then
    mutations of the classes in issue 12 (bad cells, cell counts, order, duplicates,
    headers, BOM, CRLF, comments, truncation)."""
    names = list(columns)
    if draw(st.booleans()):
        names = draw(st.permutations(names))
    extra = draw(st.sampled_from([[]] * 8 + [["junk"], [names[0]], ["emg_raw_V"], ["stimulation"]]))
    names = names + extra
    n = draw(st.sampled_from([40, 17, 120, 300, 40, 0, 1, 2]))
    t0 = draw(st.sampled_from([0.0] * 6 + [4e-4, 0.3, 10.0, -5.0]))
    dt = draw(st.sampled_from([1e-3, 1e-3, 1e-3, 2e-3, 0.01, 1.0]))
    jitter = draw(st.sampled_from([0.0] * 6 + [0.3]))
    rng = draw(st.randoms(use_true_random=True))
    rows = []
    for i in range(n):
        t = t0 + i * dt * (1 + jitter * rng.uniform(-1, 1))
        row = []
        for name in names:
            if name == "time_s":
                row.append(f"{t:.6f}")
            elif name in columns:
                row.append(number(columns[name](rng, t)))
            else:
                row.append(str(rng.random()))
        rows.append(row)
    for _ in range(draw(st.sampled_from([0, 0, 0, 1, 2]))):
        if not rows:
            break
        op = draw(st.sampled_from(["cell", "drop", "add", "swap", "dup", "blank", "comment"]))
        r = rng.randrange(len(rows))
        if op == "cell" and rows[r]:
            rows[r][rng.randrange(len(rows[r]))] = rng.choice(BAD_CELLS)
        elif op == "drop" and rows[r]:
            rows[r].pop()
        elif op == "add":
            rows[r].append("0")
        elif op == "swap":
            q = rng.randrange(len(rows))
            rows[r], rows[q] = rows[q], rows[r]
        elif op == "dup":
            rows.insert(r, list(rows[r]))
        elif op == "blank":
            rows.insert(r, [])
        else:
            rows.insert(r, ["# impact_s: " + rng.choice(["0.01", "nan", "-5", "x", "1e9"])])
    meta = draw(
        st.sampled_from(["", "", "", "# impact_s: 0.01\n", "# impact_s: nan\n", "# a: b\n"])
    )
    lines = [",".join(names)] + [",".join(r) for r in rows]
    newline = draw(st.sampled_from(["\n", "\r\n"]))
    text = meta + newline.join(lines) + newline
    if draw(st.booleans()):
        text = "\ufeff" + text
    data = text.encode()
    cut = draw(st.sampled_from([None] * 8 + ["cut", "latin1"]))
    if cut == "cut":
        data = data[: rng.randrange(len(data) + 1)]
    elif cut == "latin1":
        data = data + "é".encode("latin-1")
    return data


# Out-of-range values are rare per cell (a file has tens to hundreds of cells), so that
# about as many files are accepted as refused for each reason.
def stim_value(rng, t):
    return rng.random() if rng.random() < 0.998 else rng.choice([1.5, -0.1])


def raw_emg(rng, t):
    return rng.gauss(0, 0.5) if rng.random() < 0.998 else rng.choice([0.3, 50.0])


def angle(rng, t):
    return rng.uniform(-30, 30) if rng.random() < 0.998 else 95.0


def run(args):
    """(rc, stderr) of the CLI, in-process."""
    err = pyio.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(pyio.StringIO()):
        try:
            rc = main([str(a) for a in args])
        except SystemExit as exc:  # argparse
            rc = exc.code
    return rc, err.getvalue()


def outcome(rc, err):
    """A label for hypothesis's statistics: ok, or the refusal's message."""
    event(f"rc {rc}: {err.split(': ')[-1][:40] if rc else 'ok'}")


def check(rc, err, out: Path, before, named: list[str]):
    assert "Traceback" not in err
    if rc == 0:
        manifest = json.loads((out / "manifest.json").read_text())
        assert manifest["complete"] is True
        files = snapshot(out)
        assert set(files) - {"manifest.json"} == set(manifest["files"])
        for name, meta in manifest["files"].items():
            assert hashlib.sha256(files[name]).hexdigest() == meta["sha256"], name
    else:
        assert rc == 2, err
        assert any(n in err for n in named) or "--" in err, err
        assert snapshot(out) == before
    # Beside OUT: no scratch or old folder of the tool's, every one of the user's intact.
    siblings = json.loads((out.parent / "siblings.json").read_text())
    assert sorted(p.name for p in out.parent.iterdir() if p.name.startswith(".")) == siblings
    for name in siblings:
        assert (out.parent / name / "important.txt").read_text() == "keep"


@given(data=st.data())
def test_fuzz_stimulation_files(data):
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        out, _ = data.draw(out_state(root))
        before = snapshot(out)
        columns = data.draw(
            st.sampled_from(
                [
                    {"time_s": None, "stimulation": stim_value},
                    {"time_s": None, "emg_raw_V": raw_emg},
                ]
            )
        )
        stim = root / "stim.csv"
        stim.write_bytes(data.draw(table(columns)))
        args = ["isometric", "--stim", stim, "--max-duration", "0.5", "--out", out]
        rc, err = run(args)
        outcome(rc, err)
        check(rc, err, out, before, [str(stim), str(out)])


@given(data=st.data())
def test_fuzz_stroke_and_motion_files(data):
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        out, _ = data.draw(out_state(root))
        before = snapshot(out)
        emg_col = data.draw(st.sampled_from(["emg", "emg_raw_V"]))
        stroke = {
            "time_s": None,
            emg_col: stim_value if emg_col == "emg" else raw_emg,
            "flexion_deg": angle,
            "deviation_deg": angle,
        }
        path = root / "stroke.csv"
        path.write_bytes(data.draw(table(stroke)))
        args = ["backhand", "--input", path, "--variant", "dynamic", "--max-duration", "0.5"]
        named = [str(path), str(out)]
        if data.draw(st.booleans()):  # the same angles as an OpenSim motion file
            mot = root / data.draw(st.sampled_from(["s.mot", "s.sto"]))
            mot.write_bytes(data.draw(motion(path.read_bytes())))
            args = ["backhand", "--input", mot, "--emg", path, "--flexion-column",
                    "flexion_deg", "--deviation-column", "deviation_deg", "--variant",
                    "dynamic", "--max-duration", "0.5"]  # fmt: skip
            named.append(str(mot))
        rc, err = run([*args, "--out", out])
        outcome(rc, err)
        check(rc, err, out, before, named)


@st.composite
def motion(draw, csv_bytes: bytes):
    """The stroke CSV rewritten as a .mot, with a drawn (possibly broken) header."""
    text = csv_bytes.decode("utf-8", errors="replace").lstrip("\ufeff")
    body = [ln for ln in text.splitlines() if ln and not ln.startswith("#")]
    if body:
        body[0] = body[0].replace("time_s", "time")
    header = ["stroke", "version=1"]
    header.append(draw(st.sampled_from(
        ["inDegrees=yes", "inDegrees=no", "inDegrees=true", "inDegrees", "indegrees = YES", ""]
    )))  # fmt: skip
    if draw(st.booleans()):
        header.append("endheader")
    sep = draw(st.sampled_from(["\t", " ", "  "]))
    return ("\n".join(header + [ln.replace(",", sep) for ln in body]) + "\n").encode()


def _generate_models():
    script = Path(__file__).resolve().parents[1] / "scripts" / "generate_models.py"
    spec = importlib.util.spec_from_file_location("generate_models", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.main


GENERATE = _generate_models()
CENTROID_COLUMNS = "muscle_x_mm,muscle_y_mm,muscle_area_mm2,tendon_x_mm,tendon_y_mm,tendon_area_mm2"


HEADER_LINES = [
    "# pitch_mm: 5\n",
    "# pitch_mm: -1\n",
    "# pitch_mm: x\n",
    "# joint_origin_mm: 0 0\n",
    "# joint_origin_mm: 1e9 0 0\n",
]


@st.composite
def centroid_file(draw):
    rng = draw(st.randoms(use_true_random=True))
    header = "# muscle: fpl\n# posture: test\n"
    if draw(st.integers(0, 4)) == 4:
        header += draw(st.sampled_from(HEADER_LINES))
    if draw(st.integers(0, 9)) == 9:
        header = header.replace("# posture: test\n", "")
    n_muscle, n_tendon = (
        draw(st.sampled_from([5, 8, 3, 2, 0])),
        draw(st.sampled_from([3, 5, 2, 1, 0])),
    )
    scale = draw(st.sampled_from([1.0] * 6 + [1e3, 1e308]))
    rows = []
    for k in range(n_muscle + n_tendon):
        x, y = rng.uniform(-10, 10) * scale, rng.uniform(-10, 10)
        area = rng.uniform(5, 60)
        cells = [f"{x}", f"{y}", f"{area}", "", "", ""]
        if k >= n_muscle:
            cells = ["", "", "", f"{x}", f"{y}", f"{area / 4}"]
        if rng.random() < 0.03:
            cells[rng.randrange(6)] = rng.choice(BAD_CELLS)
        rows.append(f"{k if rng.random() > 0.02 else 0}," + ",".join(cells))
    return (header + "slice," + CENTROID_COLUMNS + "\n" + "\n".join(rows) + "\n").encode()


@given(data=st.data())
def test_fuzz_centroid_files(data):
    import mujoco

    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        path = root / "c.csv"
        path.write_bytes(data.draw(centroid_file()))
        ecrb = resources.files("forearm_sim.data") / "ecrb_centroids.csv"
        out = root / "models"
        out.mkdir()
        rc, err = run_script(["--fpl", path, "--ecrb", ecrb, "--out", out])
        outcome(rc, err)
        assert "Traceback" not in err
        if rc == 0:
            mujoco.MjModel.from_xml_path(str(out / "thumb_ip.xml"))
        else:
            assert rc == 2 and str(path) in err, err
            assert list(out.iterdir()) == []


def run_script(args):
    err = pyio.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(pyio.StringIO()):
        rc = GENERATE([str(a) for a in args])
    return rc, err.getvalue()


@pytest.mark.parametrize("name", ["stim.csv"])
def test_fuzz_property_catches_a_traceback(tmp_path, name):
    """The property's own check can fail: a folder changed by a refused run is caught."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "x").write_text("u")
    before = snapshot(out)
    (out / "x").write_text("changed")
    with pytest.raises(AssertionError):
        check(2, f"{name}: bad", out, before, [name])
