"""The one table reader: CSV and OpenSim .mot/.sto, and EMG read from either."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import cli_in_process as cli
from numpy.testing import assert_allclose

from forearm_sim.errors import InputFileError
from forearm_sim.experiments import backhand as bh
from forearm_sim.io import output, tables

T = np.arange(0.0, 0.2, 1e-3)
NOVICE = Path(__file__).parents[1] / "forearm_sim" / "data" / "backhand_novice.csv"
EMG = 0.3 + 0.2 * np.sin(2 * np.pi * 5 * T)


def sto_text(labels, rows, *, header=("inDegrees=no",), sep="\t"):
    """An OpenSim version-1 storage file, as OpenSim writes one."""
    head = ["Normalized EMG", "version=1", f"nRows={len(rows)}", f"nColumns={len(labels)}"]
    lines = [*head, *header, "endheader", sep.join(labels)]
    lines += [sep.join(f"{v:.10g}" for v in row) for row in rows]
    return "\n".join(lines) + "\n"


def test_a_storage_file_reads_as_the_same_csv(tmp_path):
    rows = np.column_stack([T, EMG, 1 - EMG])
    (tmp_path / "e.csv").write_text(
        "time_s,ecrb,fcr\n" + "\n".join(",".join(f"{v:.10g}" for v in r) for r in rows) + "\n"
    )
    (tmp_path / "e.sto").write_text(sto_text(["time", "ecrb", "fcr"], rows))
    # The older motion header (no version line, space-separated labels and numbers).
    old = "emg\ndatacolumns 3\ndatarows 200\nrange 0 0.199\nendheader\ntime  ecrb  fcr\n"
    old += "\n".join("  ".join(f"{v:.10g}" for v in r) for r in rows) + "\n"
    (tmp_path / "e.mot").write_text(old)
    csv = tables.read_table(tmp_path / "e.csv", required=("time_s", "ecrb", "fcr"))
    for name in ("e.sto", "e.mot"):
        t = tables.read_table(tmp_path / name, required=("time", "ecrb"), optional=("fcr",))
        assert t.format is tables.TableFormat.OPENSIM
        assert t.header_line == (7 if name == "e.sto" else 6)
        assert_allclose(t.columns["time"], csv.columns["time_s"], rtol=0, atol=0)
        for c in ("ecrb", "fcr"):
            assert_allclose(t.columns[c], csv.columns[c], rtol=0, atol=0)
        assert t.line(0) == t.header_line + 1 and t.line(199) == t.header_line + 200
    assert tables.read_table(tmp_path / "e.sto").meta["indegrees"] == ("no", 5)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda s: s.replace("0.001\t", "0.001\tabc\t", 1), r", line 9: has 4 cells, expected 3"),
        (
            lambda s: s.replace("\n0.002\t", "\nx\t", 1),
            r", line 10, column 'time': not a number: 'x'",
        ),
        (
            lambda s: s.replace("time\tecrb\tfcr", "time\tecrb\tecrb"),
            r", line 7, column 'ecrb': column name appears twice \(columns 2 and 3\)",
        ),
        (
            lambda s: s.replace("time\tecrb", "time\tECRB_emg"),
            r", line 7: required column 'ecrb' is missing \(columns: time, ECRB_emg, fcr\)",
        ),
        (
            lambda s: s.replace("nRows=200", "nRows=200\nnRows=3"),
            r", line 4: 'nrows' given twice \('200' on line 3\)",
        ),
        (lambda s: s.replace("endheader", "end"), r": no 'endheader' line"),
        (lambda s: s.replace("inDegrees=no", "inDegrees=maybe"), r", line 5: inDegrees must be"),
    ],
)
def test_storage_errors_name_the_file_line_and_column(tmp_path, edit, message):
    path = tmp_path / "e.sto"
    path.write_text(edit(sto_text(["time", "ecrb", "fcr"], np.column_stack([T, EMG, EMG]))))
    with pytest.raises(InputFileError, match=rf"e.sto{message}"):
        tables.read_table(path, required=("time", "ecrb"))


def test_emg_round_trips_through_our_own_sto(tmp_path):
    path = tmp_path / "emg.sto"
    raw = np.random.default_rng(3).normal(0.0, 0.2, T.size) * EMG
    output.write_sto(path, {"time_s": T, "ecrb_emg": EMG, "ecrb_emg_raw_V": raw}, name="emg")
    t, emg = tables.read_emg(path, column="ecrb_emg")
    assert_allclose(t, T, rtol=1e-9, atol=1e-15)
    assert_allclose(emg, EMG, rtol=1e-9)  # 10 significant digits written
    # A column whose name ends in _raw_V is raw EMG, processed as a CSV's emg_raw_V is.
    csv = tmp_path / "emg.csv"
    csv.write_text(
        "time_s,emg_raw_V\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, raw))
    )
    _, from_csv = tables.read_emg(csv)
    _, from_sto = tables.read_emg(path, column="ecrb_emg_raw_V")
    assert_allclose(from_sto, from_csv, rtol=1e-7, atol=1e-9)
    assert from_sto.max() > 0.5  # normalised to its own peak: a real envelope
    with pytest.raises(InputFileError, match=r"emg.sto, line 7: required column 'fcr_emg'"):
        tables.read_emg(path, column="fcr_emg")


def _peak(out, variant="dynamic"):
    summary = json.loads((out / "summary.json").read_text())["muscles"]["ecrb"]
    return summary[variant]["peak_force_N"]


def test_backhand_replays_its_own_sto_with_the_emg_from_a_column(tmp_path, capsys):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    one = ("--variant", "dynamic")
    assert cli(capsys, "backhand", "--group", "novice", *one, "--format", "sto", "--out", a)[0] == 0
    sto = a / "timeseries.sto"
    angles = ("--flexion-column", "flexion_rad", "--deviation-column", "deviation_rad")
    rc, err = cli(
        capsys, "backhand", "--input", sto, *angles, "--emg", sto,
        "--emg-column", "ecrb_stimulation", *one, "--out", b,
    )  # fmt: skip
    assert rc == 0, err
    # Without --emg, the named column of the motion file itself.
    rc, err = cli(
        capsys, "backhand", "--input", sto, *angles, "--emg-column", "ecrb_stimulation", *one,
        "--out", c,
    )  # fmt: skip
    assert rc == 0, err
    # The replay of the replay's own kinematics and stimulation (on the same 0.5 ms grid,
    # written to 10 significant digits) gives its force again: measured 4e-12 apart.
    assert_allclose(_peak(b), _peak(a), rtol=1e-9)
    assert _peak(c) == _peak(b)


def test_emg_from_a_hand_written_opensim_mot(tmp_path, capsys):
    stroke = bh.builtin_stroke("novice")
    kin = tmp_path / "stroke.csv"
    lines = ["time_s,flexion_deg,deviation_deg"]
    lines += [
        f"{float(t)!r},{float(np.degrees(f))!r},{float(np.degrees(d))!r}"
        for t, f, d in zip(stroke.kin_time, stroke.flexion, stroke.deviation)
    ]
    kin.write_text("\n".join(lines) + "\n")
    emg = stroke.emg["ecrb"]
    rows = np.column_stack([stroke.emg_time, emg, np.zeros_like(emg)])
    mot = tmp_path / "emg.mot"
    mot.write_text(sto_text(["time", "ECRB", "FCR"], rows, header=("inDegrees=yes",)))
    csv = tmp_path / "emg.csv"
    csv.write_text("time_s,emg\n" + "".join(f"{t:.10g},{e:.10g}\n" for t, e, _ in rows))
    one = ("--variant", "dynamic")
    rc, err = cli(
        capsys, "backhand", "--input", kin, "--emg", mot, "--emg-column", "ECRB", *one,
        "--out", tmp_path / "m",
    )  # fmt: skip
    assert rc == 0, err
    rc, err = cli(capsys, "backhand", "--input", kin, "--emg", csv, *one, "--out", tmp_path / "c")
    assert rc == 0, err
    assert _peak(tmp_path / "m") == _peak(tmp_path / "c")  # the same numbers, the same run
    assert 60.0 < _peak(tmp_path / "m") < 70.0  # the novice stroke's 65.3 N

    rc, err = cli(
        capsys, "backhand", "--input", kin, "--emg", mot, "--emg-column", "ecrb",
        "--out", tmp_path / "x",
    )  # fmt: skip
    assert rc == 2
    assert f"{mot}, line 7: required column 'ecrb' is missing (columns: time, ECRB, FCR)" in err
    assert not (tmp_path / "x").exists()
    rc, err = cli(
        capsys, "backhand", "--input", kin, "--emg", mot, "--out", tmp_path / "x"
    )  # no --emg-column and no 'emg' column
    assert rc == 2 and f"{mot}, line 7: needs a 'emg' or an 'emg_raw_V' column" in err


def test_emg_column_belongs_to_a_file(tmp_path, capsys):
    rc, err = cli(
        capsys, "backhand", "--group", "novice", "--emg-column", "x", "--out", tmp_path / "o"
    )
    assert rc == 2 and "--emg-column applies to --input" in err


def test_stimulation_from_a_storage_file_runs_as_the_csv(tmp_path, capsys):
    t = np.arange(0.0, 0.3, 1e-3)
    u = np.where((t > 0.05) & (t < 0.2), 0.5, 0.0)
    output.write_sto(tmp_path / "s.sto", {"time_s": t, "stimulation": u}, name="stim")
    (tmp_path / "s.csv").write_text(
        "time_s,stimulation\n" + "".join(f"{a:.10g},{b:.10g}\n" for a, b in zip(t, u))
    )
    for name in ("s.sto", "s.csv"):
        rc, err = cli(capsys, "isometric", "--stim", tmp_path / name, "--out", tmp_path / name[2:])
        assert rc == 0, err
    sto, csv = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("sto", "csv"))
    assert sto["peak_force_N"] == csv["peak_force_N"] > 20.0


def test_centroid_notes_may_span_lines_and_other_keys_may_not_repeat(tmp_path):
    from forearm_sim.geometry.centroids import read_centroids

    body = "slice,muscle_x_mm,muscle_y_mm,muscle_area_mm2,tendon_x_mm,tendon_y_mm,tendon_area_mm2\n"
    body += "0,0,0,10,,,\n1,0,1,10,,,\n2,,,,0,2,3\n"
    path = tmp_path / "c.csv"
    path.write_text("# muscle: fpl\n# posture: p\n# note: one\n# note: two\n" + body)
    assert read_centroids(path).header["note"] == "one\ntwo"
    path.write_text("# muscle: fpl\n# posture: p\n# muscle: ecrb\n" + body)
    with pytest.raises(InputFileError, match=r"c.csv, line 3: 'muscle' given twice \('fpl'"):
        read_centroids(path)


@pytest.mark.skipif(
    importlib.util.find_spec("opensim") is None,
    reason="the opensim package (PyPI 'opensim') is not installed; install it to check "
    "that we read the .sto files OpenSim writes",
)
def test_we_read_the_emg_opensim_writes(tmp_path):
    import opensim

    table = opensim.TimeSeriesTable()
    labels = opensim.StdVectorString()
    for name in ("ECRB", "FCR"):
        labels.append(name)
    table.setColumnLabels(labels)
    for t, e in zip(T, EMG):
        table.appendRow(float(t), opensim.RowVector([float(e), 0.0]))
    table.addTableMetaDataString("inDegrees", "no")
    path = tmp_path / "emg.sto"
    opensim.STOFileAdapter.write(table, str(path))  # its own header: version=3, DataType
    t, emg = tables.read_emg(path, column="ECRB")
    assert_allclose(t, T, rtol=1e-12, atol=1e-15)
    assert_allclose(emg, EMG, rtol=1e-12)


# --- Hostile inputs (issue 22) -----------------------------------------------------------


def test_a_long_line_is_refused_before_it_is_read_whole(tmp_path):
    """A line past MAX_LINE_CHARS is refused naming its line; reading a 10 MB line costs
    at most a chunk of memory (it used to pad every line to the longest: 11 GiB)."""
    import subprocess
    import sys

    path = tmp_path / "long.csv"
    path.write_text("time_s,stimulation\n0,0\n" + ",".join(["0.5"] * 2_000_000) + "\n")
    with pytest.raises(InputFileError, match=r"long.csv, line 3: line longer than 65536"):
        tables.read_stimulation(path)
    code = (
        "import resource, sys\n"
        "from forearm_sim.io import tables\n"
        "base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "try:\n    tables.read_stimulation(sys.argv[1])\nexcept Exception as e:\n    print(e)\n"
        "print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base) // 1024)\n"
    )
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True)
    message, grew_mb = out.stdout.strip().splitlines()
    assert "line longer than" in message
    assert int(grew_mb) < 50, grew_mb  # MB of peak RSS above the imports


def test_an_endless_line_is_refused(tmp_path):
    """A device never ends: refused before it is read. A (sparse) file of 100 MB of NUL
    bytes is one line, refused once the reader is past the line limit."""
    with pytest.raises(InputFileError, match=r"/dev/zero: is a device, not a file"):
        tables.read_stimulation("/dev/zero")
    path = tmp_path / "zeros.csv"
    with open(path, "wb") as f:
        f.truncate(100 << 20)
    with pytest.raises(InputFileError, match=r"zeros.csv, line 1: line longer than"):
        tables.read_stimulation(path)


def test_line_numbers_hold_after_a_crlf_line_at_the_limit(tmp_path):
    """A CRLF line of exactly MAX_LINE_CHARS characters (its end beyond) is refused as
    too long, not split into a line and a blank one that shifts every line number."""
    cell = "0.5" + "0" * (tables.MAX_LINE_CHARS - 5)  # "0,<cell>" is MAX_LINE_CHARS long
    path = tmp_path / "crlf.csv"
    path.write_bytes(f"time_s,stimulation\r\n0,{cell}\r\n0.1,x\r\n".encode())
    with pytest.raises(InputFileError, match=r"crlf.csv, line 2: line longer than"):
        tables.read_stimulation(path)


def test_ordinary_comments_may_repeat_but_a_key_the_reader_uses_may_not(tmp_path):
    rows = "time_s,stimulation\n0,0\n0.1,0.5\n0.2,0\n"
    ok = tmp_path / "ok.csv"
    ok.write_text("# subject: A\n# subject: B\n# see: http://a\n# see: http://b\n" + rows)
    t, u = tables.read_stimulation(ok)
    assert u.max() == pytest.approx(0.5)
    stroke = tmp_path / "s.csv"
    text = NOVICE.read_text()
    stroke.write_text("# impact_s: 1.0\n# impact_s: 1.2\n" + text)
    with pytest.raises(InputFileError, match=r"'impact_s' given twice \('1.0' on line 1\)"):
        bh.load_stroke(stroke)


def test_an_emg_column_of_no_wrist_muscle_is_refused(tmp_path):
    text = NOVICE.read_text().splitlines()
    header_at = next(i for i, s in enumerate(text) if not s.startswith("#"))
    for bogus in ("emg_bogus", "emg_fpl"):
        lines = list(text)
        lines[header_at] += f",{bogus}"
        lines[header_at + 1 :] = [s + ",0.1" if s and not s.startswith("#") else s
                                  for s in lines[header_at + 1 :]]  # fmt: skip
        path = tmp_path / f"{bogus}.csv"
        path.write_text("\n".join(lines) + "\n")
        with pytest.raises(InputFileError, match=rf"column '{bogus}': EMG column of no wrist"):
            bh.load_stroke(path)


@pytest.mark.parametrize(("key", "value", "actual"), [("nRows", 199, 200), ("nColumns", 4, 3)])
def test_a_storage_header_that_miscounts_is_refused(tmp_path, key, value, actual):
    path = tmp_path / "e.sto"
    text = sto_text(["time", "ecrb", "fcr"], np.column_stack([T, EMG, EMG]))
    path.write_text(text.replace(f"{key}={actual}", f"{key}={value}"))
    with pytest.raises(InputFileError, match=rf"header says {key}={value}, the file has {actual}"):
        tables.read_table(path)


def test_a_stroke_may_reach_the_models_range_exactly(tmp_path):
    """The range's ends are the degrees the model is built from (70° flexion, -30° and 45°
    deviation), written exactly: a stroke at 70.0° is inside (written to six digits, the
    range was ±69.99997°, and 70° was refused)."""
    ranges = bh.model_angle_ranges()
    assert ranges["flexion_deg"] == (-70.0, 70.0)
    lines = NOVICE.read_text().splitlines()
    header_at = next(i for i, s in enumerate(lines) if not s.startswith("#"))
    names = lines[header_at].split(",")
    col = names.index("flexion_deg")
    row = lines[header_at + 1].split(",")
    row[col] = "70.0"
    lines[header_at + 1] = ",".join(row)
    path = tmp_path / "edge.csv"
    path.write_text("\n".join(lines) + "\n")
    stroke = bh.load_stroke(path)
    assert np.degrees(stroke.flexion.max()) == pytest.approx(70.0, abs=1e-12)


def test_a_measured_trace_written_in_ms_is_refused(tmp_path):
    """A 20 ms raw EMG at 2 kHz written in ms (0, 0.5, ..., 20 'seconds'), and a stroke
    written in ms, are refused: samples 0.5 s apart cannot carry a measured signal."""
    t = np.arange(0.0, 20.5, 0.5)
    raw = tmp_path / "raw.csv"
    raw.write_text("time_s,emg_raw_V\n" + "".join(f"{a:g},{0.1 * (-1) ** i:g}\n"
                                                 for i, a in enumerate(t)))  # fmt: skip
    with pytest.raises(InputFileError, match=r"samples are 0.5 s apart .*is the time in ms\?"):
        tables.read_stimulation(raw)
    lines = NOVICE.read_text().splitlines()
    header_at = next(i for i, s in enumerate(lines) if not s.startswith("#"))
    rows = [s.split(",") for s in lines[header_at + 1 :]]
    col = lines[header_at].split(",").index("time_s")
    for r in rows:
        r[col] = f"{float(r[col]) * 1000:.6g}"
    path = tmp_path / "ms.csv"
    path.write_text("\n".join([lines[header_at], *(",".join(r) for r in rows)]) + "\n")
    with pytest.raises(InputFileError, match=r"ms.csv, line .*column 'time_s'.*in ms\?"):
        bh.load_stroke(path, max_duration=1e6)
    # A processed stimulation may be breakpoints, of any number: a 6 s raised cosine in 25
    # points 0.25 s apart is valid (the rule is for measured signals).
    tb = np.arange(25) * 0.25
    bp = tmp_path / "bp.csv"
    bp.write_text("time_s,stimulation\n" + "".join(
        f"{a:g},{0.5 - 0.5 * np.cos(2 * np.pi * a / 6):.6f}\n" for a in tb))  # fmt: skip
    assert tables.read_stimulation(bp)[1].max() == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("fmt", ["csv", "mot"])
def test_radians_where_degrees_belong_are_refused(tmp_path, fmt):
    stroke = bh.builtin_stroke("novice")
    t, fe, dev = stroke.kin_time, stroke.flexion, stroke.deviation  # radians
    if fmt == "csv":
        path = tmp_path / "rad.csv"
        path.write_text("time_s,flexion_deg,deviation_deg,emg\n" + "".join(
            f"{a:.6f},{b:.6f},{c:.6f},0.2\n" for a, b, c in zip(t, fe, dev)))  # fmt: skip
        kwargs = {}
    else:
        path = tmp_path / "rad.mot"
        path.write_text("stroke\ninDegrees=yes\nendheader\ntime\tflexion\tdeviation\temg\n"
                        + "".join(f"{a:.6f}\t{b:.6f}\t{c:.6f}\t0.2\n"
                                  for a, b, c in zip(t, fe, dev)))  # fmt: skip
        kwargs = {"emg_column": "emg"}
    with pytest.raises(InputFileError, match=r"stay within ±1.571 .*these look like radians"):
        bh.load_stroke(path, **kwargs)
