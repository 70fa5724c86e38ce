"""Issue 12, silently wrong results and vague messages: each case a user can write is
refused with rc 2 and a message naming the file, line, column or option (no traceback),
or, where it is valid, gives the result it means."""

import json
import re

import numpy as np
import pytest
from conftest import cli_in_process as cli
from numpy.testing import assert_allclose

from forearm_sim.coupling.simulation import stimulation_schedule
from forearm_sim.errors import InputFileError
from forearm_sim.experiments import backhand as bh
from forearm_sim.io import tables
from forearm_sim.muscle import signals


def pulse(t0=0.0, n=1001, dt=1e-3):
    t = t0 + np.arange(n) * dt
    return t, 0.5 * np.exp(-(((t - t0 - 0.5) / 0.1) ** 2))


def write_csv(path, header, *columns, pre="", newline="\n"):
    rows = [",".join(f"{v:.9g}" for v in row) for row in zip(*columns)]
    path.write_text(pre + header + newline + newline.join(rows) + newline)
    return path


def stim_file(tmp_path, t0=0.0, name="stim.csv", **kw):
    return write_csv(tmp_path / name, "time_s,stimulation", *pulse(t0), **kw)


def peak(out):
    return json.loads((out / "summary.json").read_text())["peak_force_N"]


# --- Stimulation time must start at 0 --------------------------------------------------


@pytest.mark.parametrize("t0", [10.0, -5.0, 0.3])
def test_stimulation_not_starting_at_zero_is_refused(tmp_path, capsys, t0):
    path = stim_file(tmp_path, t0)
    rc, err = cli(capsys, "isometric", "--stim", path, "--out", tmp_path / "o")
    assert rc == 2
    assert re.search(r"stim.csv, line 2, column 'time_s': time must start at 0 s", err), err
    assert not (tmp_path / "o").exists()


def test_stimulation_schedule_refuses_a_trace_off_the_simulation_clock():
    t, u = pulse(10.0)
    with pytest.raises(ValueError, match=r"time\[0\]: time must start at 0 s"):
        stimulation_schedule(t, u, 0.05)


def test_stimulation_from_zero_runs_its_whole_length_bom_and_crlf_accepted(tmp_path, capsys):
    plain = stim_file(tmp_path)
    bom = stim_file(tmp_path, name="bom.csv", pre="\ufeff", newline="\r\n")
    assert cli(capsys, "isometric", "--stim", plain, "--out", tmp_path / "a")[0] == 0
    assert cli(capsys, "isometric", "--stim", bom, "--out", tmp_path / "b")[0] == 0
    assert peak(tmp_path / "a") > 20.0  # u = 0.5 pulse: a real contraction
    assert peak(tmp_path / "a") == peak(tmp_path / "b")
    last = (tmp_path / "a" / "timeseries.csv").read_text().splitlines()[-1]
    assert_allclose(float(last.split(",")[0]), 1.0, atol=1e-9)  # the trace's last time


# --- Time rules: one row, ms, absurd lengths ------------------------------------------


@pytest.mark.parametrize(
    "body, message",
    [
        ("time_s,stimulation\n0,0.5\n", r"line 2, column 'time_s': needs at least 2 samples"),
        (
            "time_s,stimulation\n"
            + "\n".join(f"{k},{0.5 if 1000 < k < 2000 else 0}" for k in range(3001)),
            r"line 3002, column 'time_s': time spans 3000 s, more than the maximum "
            r"duration 60 s \(is time in ms\?",
        ),
        ("time_s,stimulation\n0,0\n1e308,0.5\n", r"line 3, column .time_s.: time spans 1e\+308 s"),
        ("time_s,stimulation\n0,0\n1e6,0.5\n", r"line 3, column .time_s.: time spans 1e\+06 s"),
        (
            "time_s,stimulation,emg_raw_V\n0,0,0.1\n0.001,0,0.2\n",
            r"line 1: has both 'stimulation' and 'emg_raw_V' columns; give only one",
        ),
        (
            "time_s,stimulation,stimulation\n0,0,0.1\n0.001,0,0.2\n",
            r"line 1, column 'stimulation': column name appears twice \(columns 2 and 3\)",
        ),
    ],
)
def test_bad_stimulation_files(tmp_path, capsys, body, message):
    path = tmp_path / "stim.csv"
    path.write_text(body)
    rc, err = cli(capsys, "isometric", "--stim", path, "--out", tmp_path / "o")
    assert rc == 2
    assert re.search("stim.csv, " + message, err), err


def test_max_duration_option_allows_a_longer_trace(tmp_path, capsys):
    t = np.arange(0, 61.0, 0.1)
    path = write_csv(tmp_path / "long.csv", "time_s,stimulation", t, np.full(t.size, 0.1))
    assert cli(capsys, "isometric", "--stim", path, "--out", tmp_path / "o")[0] == 2
    rc, err = cli(
        capsys, "isometric", "--stim", path, "--max-duration", "61", "--out", tmp_path / "o"
    )
    assert rc == 0, err
    rc, err = cli(capsys, "isometric", "--stim", path, "--max-duration", "-1", "--out", "x")
    assert rc == 2 and "--max-duration: must be a finite number > 0, got '-1'" in err


# --- Raw EMG ------------------------------------------------------------------------


def test_flat_raw_emg_is_refused_not_read_as_maximal(tmp_path, capsys):
    t = np.arange(0, 1.0, 1e-3)
    path = write_csv(tmp_path / "flat.csv", "time_s,emg_raw_V", t, np.full(t.size, 0.3))
    rc, err = cli(capsys, "isometric", "--stim", path, "--out", tmp_path / "o")
    assert rc == 2
    assert "flat.csv, column 'emg_raw_V': raw EMG is flat" in err
    with pytest.raises(ValueError, match="below the 1e-06 V floor"):
        signals.stimulation_from_emg(np.full(1000, 0.3), fs=1000.0)


def test_non_uniform_raw_emg_sampling_is_refused(tmp_path):
    t = np.arange(0, 1.0, 1e-3)
    t[500:] += 0.0005  # one interval of 1.5 ms
    raw = np.random.default_rng(1).standard_normal(t.size) * 1e-3
    path = write_csv(tmp_path / "emg.csv", "time_s,emg_raw_V", t, raw)
    with pytest.raises(
        InputFileError,
        match=r"emg.csv, line 502, column 'time_s': sampling is "
        r"not uniform",
    ):
        tables.read_stimulation(path)


def test_raw_emg_in_the_wrong_unit_is_refused(tmp_path):
    t = np.arange(0, 1.0, 1e-3)
    raw = np.random.default_rng(1).standard_normal(t.size) * 50.0  # mV written as V
    path = write_csv(tmp_path / "emg.csv", "time_s,emg_raw_V", t, raw)
    with pytest.raises(InputFileError, match=r"column 'emg_raw_V': raw EMG .* is beyond ±10 V"):
        tables.read_stimulation(path)


# --- Conflicting options --------------------------------------------------------------


@pytest.mark.parametrize(
    "args, message",
    [
        (["isometric", "--preset", "slow", "--emg-max", "-5"], "--emg-max: must be a finite"),
        (["isometric", "--preset", "slow", "--emg-max", "5"], "--emg-max normalises raw EMG"),
        (["backhand", "--group", "novice", "--emg", "e.csv"], "--emg applies to --input"),
        (["backhand", "--group", "novice", "--emg-max", "2"], "no use with --group"),
        (
            [
                "stretch",
                "--muscle",
                "fpl",
                "--amplitude-deg",
                "3",
                "--duration-ms",
                "9",
                "--torque-Nm",
                "1e-12",
            ],
            "--torque-Nm 1e-12 is below the smallest hold torque",
        ),
    ],
)
def test_conflicting_or_impossible_options(tmp_path, capsys, args, message):
    rc, err = cli(capsys, *args, "--out", tmp_path / "o")
    assert rc == 2
    assert message in err, err
    assert not (tmp_path / "o").exists()


def test_emg_max_with_processed_stimulation_is_refused(tmp_path, capsys):
    rc, err = cli(
        capsys, "isometric", "--stim", stim_file(tmp_path), "--emg-max", "1", "--out", "o"
    )
    assert rc == 2 and "stim.csv: --emg-max/--mvc-emg normalise raw EMG" in err


# --- Strokes and motion files ----------------------------------------------------------


def stroke_csv(tmp_path, *, impact="1.0", t0=0.0):
    s = bh.builtin_stroke("novice")
    meta = f"# impact_s: {impact}\n" if impact is not None else ""
    return write_csv(
        tmp_path / "stroke.csv",
        "time_s,emg,flexion_deg,deviation_deg",
        s.kin_time + t0,
        np.interp(s.kin_time, s.emg_time, s.emg["ecrb"]),
        np.degrees(s.flexion),
        np.degrees(s.deviation),
        pre=meta,
    )


@pytest.mark.parametrize("impact", ["-5", "99", "nan", "soon"])
def test_impact_outside_the_stroke_is_refused_at_reading(tmp_path, impact):
    path = stroke_csv(tmp_path, impact=impact)
    with pytest.raises(
        InputFileError,
        match=rf"stroke.csv, line 1: impact_s must be a time "
        rf"within the stroke \(0..1.6014 s\), got '{impact}'",
    ):
        bh.load_stroke(path)


def test_stroke_too_short_to_replay_names_the_file(tmp_path):
    path = tmp_path / "stroke.csv"
    path.write_text("time_s,emg,flexion_deg,deviation_deg\n0,0.5,1,1\n0.001,0.5,1,1\n")
    with pytest.raises(InputFileError, match=r"stroke.csv: kinematics and EMG share 0.001 s; "
                       r"a replay needs more than two 0.0005 s steps"):  # fmt: skip
        bh.load_stroke(path)


def test_stroke_longer_than_the_limit_is_refused_before_allocating(tmp_path):
    path = tmp_path / "stroke.csv"
    path.write_text("time_s,emg,flexion_deg,deviation_deg\n0,0.1,0,0\n1e6,0.1,0,0\n")
    with pytest.raises(InputFileError, match="line 3, column 'time_s': time spans 1e\\+06 s"):
        bh.load_stroke(path)


def write_mot(path, stroke, *, in_degrees="yes", header=()):
    lines = ["stroke", *header, f"inDegrees={in_degrees}", "endheader", "time\tfe\tdev"]
    scale = np.degrees(1.0) if in_degrees == "yes" else 1.0
    lines += [
        f"{t:.6f}\t{a * scale:.10f}\t{b * scale:.10f}"
        for t, a, b in zip(stroke.kin_time, stroke.flexion, stroke.deviation)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def load_mot(mot, emg):
    return bh.load_stroke(mot, emg=emg, flexion_column="fe", deviation_column="dev")


@pytest.mark.parametrize("value", ["true", "1", "YES please", ""])
def test_in_degrees_other_than_yes_no_is_refused(tmp_path, value):
    s = bh.builtin_stroke("novice")
    mot = write_mot(tmp_path / "s.mot", s, in_degrees=value)
    with pytest.raises(InputFileError, match=r"s.mot, line 2: inDegrees must be yes or no"):
        load_mot(mot, stroke_csv(tmp_path))


def test_radians_out_of_range_name_the_files_own_value(tmp_path):
    s = bh.builtin_stroke("novice")
    wild = bh.Stroke(s.kin_time, s.flexion + 2.0, s.deviation, s.emg_time, s.emg)
    mot = write_mot(tmp_path / "s.mot", wild, in_degrees="no")
    with pytest.raises(
        InputFileError,
        match=r"s.mot, line \d+, column 'fe': .* deg is outside "
        r"the model's range .* \(the file holds radians, inDegrees=no: .* rad\)",
    ):
        load_mot(mot, stroke_csv(tmp_path))


@pytest.mark.parametrize(
    "text, message",
    [
        ("stroke\ninDegrees\nendheader\ntime\tfe\tdev\n0\t0\t0\n", "line 2: inDegrees must be"),
        ("stroke\ninDegrees=yes\nendheader\n", "line 4: no column labels after 'endheader'"),
        ("stroke\ninDegrees=yes\nendheader\ntime\tfe\tdev\n", "line 4: no data rows"),
        ("nonsense\n", "no 'endheader' line"),
    ],
)
def test_malformed_motion_headers_are_messages_not_tracebacks(tmp_path, capsys, text, message):
    mot = tmp_path / "s.mot"
    mot.write_text(text)
    emg = stroke_csv(tmp_path)
    rc, err = cli(
        capsys,
        "backhand",
        "--input",
        mot,
        "--emg",
        emg,
        "--flexion-column",
        "fe",
        "--deviation-column",
        "dev",
        "--out",
        tmp_path / "o",
    )
    assert rc == 2
    assert f"s.mot{',' if message.startswith('line') else ':'} {message}" in err, err


def test_emg_covering_a_fraction_of_the_motion_is_refused(tmp_path):
    s = bh.builtin_stroke("novice")
    long = bh.Stroke(np.linspace(0, 5, 1000), np.zeros(1000), np.zeros(1000), s.emg_time, s.emg)
    mot = write_mot(tmp_path / "s.mot", long)
    t = np.arange(0.5, 0.8, 1e-3)
    emg = write_csv(tmp_path / "emg.csv", "time_s,emg", t, np.full(t.size, 0.2))
    with pytest.raises(
        InputFileError,
        match=r"emg.csv: EMG covers 0.5..0.8 s, which shares "
        r"0.3 s of the motion's 0..5 s \(at least 90% needed\)",
    ):
        load_mot(mot, emg)


def test_motion_with_its_emg_replays_as_the_csv(tmp_path):
    s = bh.builtin_stroke("novice")
    mot = write_mot(tmp_path / "s.mot", s)
    a = load_mot(mot, stroke_csv(tmp_path))
    assert_allclose(a.flexion, s.flexion, atol=1e-9)
    assert_allclose(a.emg["ecrb"], np.interp(s.kin_time, s.emg_time, s.emg["ecrb"]), atol=1e-9)


# --- The muscle API validates its state ------------------------------------------------


@pytest.fixture(scope="module")
def fpl_muscle():
    from forearm_sim.muscle.musculotendon import Musculotendon
    from forearm_sim.muscle.parameters import fpl

    m = Musculotendon(fpl())
    return m, m.equilibrium(m.reference_mtu_length(), 0.5), m.reference_mtu_length()


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(activation=2.0), r"state.activation must be within \[0, 1\], got 2.0"),
        (dict(activation=float("nan")), r"state.activation must be within \[0, 1\], got nan"),
        (dict(cc_length=-1e-3), r"state.cc_length must be a finite number > 0, got -0.001"),
        (dict(mtu_length=-1.0), r"mtu_length must be a finite number > 0, got -1.0"),
        (dict(mtu_length=1e308), r"mtu_length must be at most 10 m, got 1e\+308"),
        (dict(dt=0.0), r"dt must be a finite number > 0, got 0.0"),
        (dict(dt=float("inf")), r"dt must be a finite number > 0, got inf"),
    ],
)
def test_muscle_step_names_the_bad_argument(fpl_muscle, change, message):
    import dataclasses

    m, state, length = fpl_muscle
    args = dict(mtu_length=length, dt=5e-4)
    fields = {k: v for k, v in change.items() if k in ("activation", "cc_length")}
    args.update({k: v for k, v in change.items() if k not in fields})
    with pytest.raises(ValueError, match=message):
        m.step(dataclasses.replace(state, **fields), 0.5, args["mtu_length"], args["dt"])


def test_muscle_simulate_checks_its_initial_state(fpl_muscle):
    from forearm_sim.muscle.musculotendon import MuscleState

    m, state, length = fpl_muscle
    t = np.arange(0, 0.01, 5e-4)
    with pytest.raises(ValueError, match=r"initial_state.activation must be within \[0, 1\]"):
        m.simulate(t, np.zeros(t.size), length, initial_state=MuscleState(1.5, state.cc_length))


# --- The centroid pipeline refuses files that cannot define a muscle -------------------

CENTROID_HEADER = "# muscle: fpl\n# posture: test\n"
CENTROID_COLS = (
    "slice,muscle_x_mm,muscle_y_mm,muscle_area_mm2,tendon_x_mm,tendon_y_mm,tendon_area_mm2\n"
)
BELLY = "0,0,0,40,,,\n1,0,1,50,,,\n2,0,2,40,,,\n"
TENDON = "3,,,,0,3,10\n4,,,,0,4,10\n"


@pytest.mark.parametrize(
    "rows, message",
    [
        (
            "0,0,0,40,,,\n1,,,,0,1,10\n2,,,,0,2,10\n",
            r"has 1 muscle slice\(s\); a muscle needs at least 3",
        ),
        (BELLY, r"has 0 tendon slice\(s\); a muscle needs at least 2"),
        (BELLY + "3,,,,0,3,10\n", r"has 1 tendon slice\(s\)"),
        ("0,,,,0,0,10\n1,,,,0,1,10\n", r"has 0 muscle slice"),
    ],
)
def test_centroid_files_that_cannot_define_a_muscle_are_refused(tmp_path, rows, message):
    import subprocess
    import sys
    from pathlib import Path

    from forearm_sim.muscle.scaling import muscle_from_centroids

    path = tmp_path / "bad.csv"
    path.write_text(CENTROID_HEADER + CENTROID_COLS + rows)
    with pytest.raises(InputFileError, match=rf"bad.csv: {message}"):
        muscle_from_centroids(path, fiber_to_muscle=0.24)
    script = Path(__file__).resolve().parents[1] / "scripts" / "generate_models.py"
    proc = subprocess.run(
        [sys.executable, str(script), "--fpl", str(path), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and re.search(rf"bad.csv: {message}", proc.stderr), proc.stderr
    assert not (tmp_path / "thumb_ip.xml").exists()


@pytest.mark.parametrize(
    "rows, message",
    [
        (
            BELLY + "3,,,,1e308,3,10\n4,,,,0,4,10\n",
            r"line 7, column 'tendon_x_mm': 1e\+308 mm is beyond",
        ),
        (
            BELLY.replace("0,1,50", "0,1,5e6") + TENDON,
            r"line 5, column 'muscle_area_mm2': 5e\+06 mm\^2",
        ),
        (
            BELLY + "3,,,,0,3,10\n2e9,,,,0,4,10\n",
            r"line 8, column 'slice': 1.1e\+10 mm is beyond",
        ),
    ],
)
def test_centroid_magnitudes_out_of_a_forearm_are_refused(tmp_path, rows, message):
    from forearm_sim.geometry.centroids import read_centroids

    path = tmp_path / "bad.csv"
    path.write_text(CENTROID_HEADER + CENTROID_COLS + rows)
    with pytest.raises(InputFileError, match=rf"bad.csv, {message}"):
        read_centroids(path)


def test_generate_models_does_not_overwrite_a_foreign_file(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    (tmp_path / "wrist.xml").write_text("<mujoco/>  my own model")
    script = Path(__file__).resolve().parents[1] / "scripts" / "generate_models.py"
    proc = subprocess.run(
        [sys.executable, str(script), "--out", str(tmp_path)], capture_output=True, text=True
    )
    assert proc.returncode == 2 and "wrist.xml: exists and lacks" in proc.stderr
    assert (tmp_path / "wrist.xml").read_text() == "<mujoco/>  my own model"
    assert not (tmp_path / "thumb_ip.xml").exists()


# --- The streaming reader -------------------------------------------------------------


def test_reader_names_lines_across_chunks_comments_and_blanks(tmp_path, monkeypatch):
    monkeypatch.setattr(tables, "_CHUNK_ROWS", 4)  # many chunks, plain and not
    body = "".join(f"{k * 1e-3},0.5\n" for k in range(10)) + "\n# note: x\n0.0105,0.5\n0.0102,0\n"
    path = tmp_path / "s.csv"
    path.write_text("# a: b\ntime_s,stimulation\n" + body)
    table = tables.read_table(path, required=("time_s", "stimulation"))
    assert [table.line(r) for r in (0, 9, 10, 11)] == [3, 12, 15, 16]
    assert table.meta == {"a": ("b", 1), "note": ("x", 14)}
    with pytest.raises(InputFileError, match=r"s.csv, line 16, column 'time_s': time must "):
        tables.read_stimulation(path)
    with pytest.raises(InputFileError, match=r"s.csv, line 8: has more than 5 data rows"):
        tables.read_table(path, required=("time_s",), max_rows=5)
