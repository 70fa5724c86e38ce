"""The command line: info JSON schema, reproduce outputs, exit codes."""

import io
import json
import math
import re
import subprocess
import sys
import tempfile

import numpy as np
import pytest
from conftest import rerun_cli, run_cli
from numpy.testing import assert_allclose

from forearm_sim.cli import main
from forearm_sim.muscle.parameters import fpl

REQUIRED = [
    "max_isometric_force",
    "optimal_fiber_length",
    "hill_a",
    "hill_b",
    "max_shortening_velocity",
    "eccentric_saturation",
    "secf_stiffness_passive",
    "secf_stiffness_max",
    "tendon_slack_length",
    "tendon_csa",
    "pcsa",
]
UNITS = {
    "max_isometric_force": "N",
    "optimal_fiber_length": "m",
    "hill_a": "N",
    "hill_b": "m/s",
    "secf_stiffness_max": "N/m",
    "tendon_csa": "m^2",
    "pcsa": "m^2",
}


def test_info_json_schema(capsys):
    assert main(["info", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data["muscles"]) == {"fpl", "ecrb", "ecrl", "ecu", "fcr", "fcu"}
    assert data["registry"]["fcu"]["full_name"] == "flexor carpi ulnaris"
    assert data["registry"]["fpl"]["model"] == "thumb"
    for muscle in data["muscles"].values():
        for name in REQUIRED:
            q = muscle[name]
            assert isinstance(q["value"], float)
            assert q["provenance"] in ("stated", "derived", "reconstructed")
            assert isinstance(q["source"], str) and isinstance(q["unit"], str)
        for name, unit in UNITS.items():
            assert muscle[name]["unit"] == unit
    assert data["muscles"]["ecrb"]["max_isometric_force"]["value"] == pytest.approx(199.4)
    assert data["muscles"]["fpl"]["secf_stiffness_passive"]["value"] == pytest.approx(
        2793.7, rel=1e-4
    )


def test_info_one_muscle_text(capsys):
    assert main(["info", "--muscle", "ecrb"]) == 0
    out = capsys.readouterr().out
    assert "ECRB" in out and "FPL\n" not in out and "hill_b" in out


def test_bad_option_exits_2():
    proc = run_cli("info", "--muscle", "xyz")
    assert proc.returncode == 2
    assert "invalid choice: 'xyz'" in proc.stderr


def test_reproduce_writes_complete_experiments(tmp_path, capsys):
    from forearm_sim.reporting.report import DONE, REPRODUCE_STEPS

    out = tmp_path / "results"
    assert main(["reproduce", "--out", str(out)]) == 0
    # stderr is not a terminal here: one plain "[  t s] step" line per step, in order,
    # and the stiffness trials at every tenth; no carriage-return bar.
    err = capsys.readouterr().err
    assert "\r" not in err
    steps = [ln.split("] ", 1)[1] for ln in err.splitlines() if ln.startswith("[")]
    assert steps == [*REPRODUCE_STEPS, DONE]
    assert "stiffness protocol: 18/18 trials" in err
    for name, duration in (("isometric_slow", 3.0), ("isometric_fast", 2.0)):
        summary = json.loads((out / name / "summary.json").read_text())
        cols = read_series(out / name / "timeseries.csv")
        # The summary is the series' own: peak force, its time and the lock's torque.
        at_peak = np.argmin(np.abs(cols["time_s"] - summary["time_to_peak_s"]))
        assert_allclose(summary["peak_force_N"], cols["fpl_force_N"].max(), rtol=1e-9)
        assert_allclose(summary["peak_force_N"], cols["fpl_force_N"][at_peak], rtol=1e-9)
        assert_allclose(
            summary["peak_torque_Nm"], np.abs(cols["ip_constraint_torque_Nm"]).max(), rtol=1e-6
        )
        assert_allclose(
            cols["fpl_tendon_stress_Pa"], cols["fpl_force_N"] / fpl().tendon_csa, rtol=1e-9
        )
        # Stimulation peaks at 0.8 at the optimal angle: a real, submaximal contraction.
        assert 0.4 < summary["peak_force_rel"] < 0.8
        assert_allclose(summary["peak_force_rel"] * fpl().max_isometric_force,
                        summary["peak_force_N"], rtol=1e-9)  # fmt: skip
        assert_allclose(cols["time_s"][-1], duration - 5e-4, atol=1e-9)
        assert_png(out / name / f"{name}.png")
        verify = subprocess.run(
            [rerun_cli(), "rrd", "verify", str(out / name / "run.rrd")], capture_output=True
        )
        assert verify.returncode == 0, verify.stderr
    for fig in (
        "fig2_1_force_length",
        "fig2_3_force_velocity",
        "fig2_5_tendon_stress_strain",
        "fig2_9_secf_stiffness",
        "fig3_5_fv_ecrb_vs_fpl",
    ):
        assert_png(out / "element_curves" / f"{fig}.png")
    assert_report_judges(out / "report.md")
    assert not list(out.glob("*.partial"))


def assert_report_judges(path):
    """Every comparison in report.md has a verdict of one of the four kinds, every thesis
    value its source, nothing "by construction" disagrees, and no project history."""
    from forearm_sim.reporting import verdict

    text = path.read_text()
    assert "MVC torque at 0° / 60°" in text
    for word in ("session", "this change", "now read", "was chosen in"):
        assert word not in text.lower(), word
    tables = {}  # header -> rows of cells
    header = None
    for line in text.splitlines():
        if not line.startswith("|"):
            header = None
            continue
        cells = [c.strip() for c in line.strip("|").split("|")]
        if header is None:
            header = tuple(cells)
            tables[header] = []
        elif not set(line) <= set("|-"):
            tables[header].append(dict(zip(header, cells)))
    judged = [t for h, t in tables.items() if "verdict" in h]
    assert len(judged) == 3  # the main table, fibre stiffness, strength map
    rows = [r for t in judged for r in t]
    assert len(rows) >= 30
    for r in rows:
        assert r["verdict"].startswith(verdict.KINDS), r
        if verdict.BY_CONSTRUCTION in r["verdict"]:
            assert verdict.DISAGREES not in r["verdict"], r
        if "source" in r:
            assert r["source"].startswith(("ch. ", "appendix")), r
    main_table = next(t for h, t in tables.items() if "source" in h)
    kinds = {k for r in main_table for k in verdict.KINDS if r["verdict"].startswith(k)}
    assert kinds == set(verdict.KINDS)  # each kind occurs: the table judges, not labels


def read_series(path):
    """timeseries.csv as name -> array."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {n: data[n] for n in data.dtype.names}


def assert_png(path):
    """A real figure: a PNG of a plausible size whose pixels are not all one colour."""
    import matplotlib.image

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = matplotlib.image.imread(path)
    assert img.shape[0] > 200 and img.shape[1] > 200
    assert img[..., :3].std() > 0.01


def test_failed_experiment_leaves_the_earlier_run_whole(tmp_path):
    from forearm_sim.io.output import RunResult, read_manifest, write_run

    def broken(_directory, _result):
        raise RuntimeError("figure failed")

    def run(summary, columns=None):
        return lambda rrd: RunResult("exp", summary, columns)

    out = tmp_path / "exp"
    write_run(out, run({"x": 1.0}, {"t": [0.0, 1.0]}), record=False)  # an earlier, complete run
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert set(before) == {"summary.json", "timeseries.csv", "manifest.json"}
    assert set(read_manifest(out)["files"]) == {"summary.json", "timeseries.csv"}
    with pytest.raises(RuntimeError):
        write_run(out, run({"x": 2.0}, {"t": [0.0, 1.0]}), record=False, figures=[broken])
    with pytest.raises(ValueError, match="non-finite"):
        write_run(out, run({"x": float("nan")}), record=False)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exp"]  # no scratch, no lock


# summary key -> (time-series column, how the summary reduces it, a floor its magnitude
# must exceed for a run that did something)
SUMMARY_FROM_SERIES = {
    "peak_force_N": ("{m}_force_N", np.max, 10.0),
    "peak_velocity_rad_s": ("ip_velocity_rad_s", np.max, 1.0),
    "peak_acceleration_rad_s2": ("ip_acceleration_rad_s2", np.max, 10.0),
    "final_angle_rad": ("ip_angle_rad", lambda x: x[-1], 0.1),
    "initial_force_N": ("{m}_force_N", lambda x: x[0], 1.0),
    "peak_extension_torque_Nm": ("flexion_constraint_torque_Nm", lambda x: np.abs(x).max(), 0.1),
    "peak_deviation_torque_Nm": ("deviation_constraint_torque_Nm", lambda x: np.abs(x).max(), 0.1),
}


@pytest.mark.parametrize(
    "args, keys",
    [
        (
            ["isometric", "--muscle", "fpl", "--preset", "fast"],
            ["peak_force_N", "peak_force_rel", "time_to_peak_s", "peak_torque_Nm"],
        ),
        (
            ["inertia", "--load", "small"],
            [
                "inertia_kgm2",
                "peak_velocity_rad_s",
                "time_of_peak_velocity_s",
                "peak_acceleration_rad_s2",
                "final_angle_rad",
                "impulse_momentum_max_angle_diff_rad",
            ],
        ),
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
                "0.75",
                "--direction",
                "release",
            ],
            [
                "initial_force_N",
                "static_stiffness_Nm_per_rad",
                "static_stiffness_N_per_mm",
                "model_series_stiffness_N_per_mm",
            ],
        ),
        (
            ["stimulate", "--muscle", "ecrb"],
            ["peak_extension_torque_Nm", "peak_deviation_torque_Nm", "torque_ratio"],
        ),
    ],
)
def test_experiment_commands_write_summary_series_and_recording(tmp_path, args, keys):
    out = tmp_path / "run"
    proc = run_cli(*args, "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    cols = read_series(out / "timeseries.csv")
    for key in keys:
        assert isinstance(summary[key], float) and math.isfinite(summary[key]), key
    # Each summary value is the series' own (an all-zero summary fails here).
    m = "fpl" if "fpl_force_N" in cols else "ecrb"
    compared = [k for k in SUMMARY_FROM_SERIES if k in summary]
    assert compared
    for key in compared:
        column, reduce, lo = SUMMARY_FROM_SERIES[key]
        assert_allclose(summary[key], reduce(cols[column.format(m=m)]), rtol=1e-6, err_msg=key)
        assert abs(summary[key]) > lo, key
    header = (out / "timeseries.csv").read_text().splitlines()[0]
    assert header.startswith("time_s,")
    verify = subprocess.run(
        [rerun_cli(), "rrd", "verify", str(out / "run.rrd")], capture_output=True, text=True
    )
    assert verify.returncode == 0, verify.stderr
    assert not (out / ".partial").exists()


def test_stiffness_protocol_command(tmp_path):
    proc = run_cli("stiffness-protocol", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    rows = (tmp_path / "stiffness.csv").read_text().splitlines()
    assert len(rows) == 1 + 18  # header + 3 rotations x 3 torques x stretch/release
    assert "recovered_secf_stiffness_N_per_mm" in rows[0]
    assert (tmp_path / "fig2_10_recovered_secf.png").exists()
    series = (tmp_path / "timeseries.csv").read_text().splitlines()
    assert series[0].startswith("trial,time_s,")
    assert float(series[-1].split(",")[0]) == 17.0
    verify = subprocess.run(
        [rerun_cli(), "rrd", "verify", str(tmp_path / "run.rrd")], capture_output=True, text=True
    )
    assert verify.returncode == 0, verify.stderr


@pytest.mark.parametrize(
    "content, message",
    [
        (None, r"stim.csv: does not exist"),
        (
            "time_s,stimulation\n0,0\n0.001,nan\n",
            r"stim.csv, line 3, column 'stimulation': not a "
            r"finite number: 'nan'",
        ),
        (
            "time_s,stimulation\n0,0\n0.001,1.5\n",
            r"stim.csv, line 3, column 'stimulation': "
            r"stimulation must be within \[0, 1\], got 1.5",
        ),
        (
            "time_s,stimulation\n0,0\n0,0.5\n",
            r"stim.csv, line 3, column 'time_s': time must "
            r"increase strictly",
        ),
        ("t,u\n0,0\n", r"stim.csv, line 1: required column 'time_s' is missing"),
        ("time_s,stimulation\n0,abc\n", r"line 2, column 'stimulation': not a number: 'abc'"),
    ],
)
def test_bad_stimulation_file_exits_2_and_leaves_the_folder_as_it_was(tmp_path, content, message):
    stim = tmp_path / "stim.csv"
    if content is not None:
        stim.write_text(content)
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("{}")  # a user's file: must survive, unchanged
    proc = run_cli(
        "isometric", "--muscle", "fpl", "--stim", str(stim), "--out", str(out), "--force"
    )
    assert proc.returncode == 2
    assert re.search(message, proc.stderr), proc.stderr
    assert [p.name for p in out.iterdir()] == ["summary.json"]
    assert (out / "summary.json").read_text() == "{}"


def test_mvc_file_normalises_raw_emg(tmp_path):
    import numpy as np

    t = np.arange(0, 2.0, 1 / 2000)
    noise = np.random.default_rng(0).standard_normal(t.size)
    mvc = tmp_path / "mvc.csv"
    mvc.write_text("time_s,emg_raw_V\n" + "\n".join(f"{a},{b}" for a, b in zip(t, noise)))
    half = tmp_path / "half.csv"
    half.write_text("time_s,emg_raw_V\n" + "\n".join(f"{a},{0.5 * b}" for a, b in zip(t, noise)))
    proc = run_cli(
        "isometric", "--stim", str(half), "--mvc-emg", str(mvc), "--out", str(tmp_path / "o")
    )
    assert proc.returncode == 0, proc.stderr
    header = (tmp_path / "o" / "timeseries.csv").read_text().splitlines()[0].split(",")
    u = np.loadtxt(
        tmp_path / "o" / "timeseries.csv",
        delimiter=",",
        skiprows=1,
        usecols=[header.index("fpl_stimulation")],
    )
    assert 0.4 < u.max() < 0.6  # half the maximal contraction's EMG


def test_raw_emg_file_is_processed(tmp_path):
    import numpy as np

    t = np.arange(0, 2.0, 1 / 2000)
    raw = np.random.default_rng(0).standard_normal(t.size) * np.exp(-(((t - 1) / 0.3) ** 2))
    stim = tmp_path / "emg.csv"
    stim.write_text("time_s,emg_raw_V\n" + "\n".join(f"{a},{b}" for a, b in zip(t, raw)))
    proc = run_cli("isometric", "--stim", str(stim), "--out", str(tmp_path / "o"))
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["peak_force_N"] > 10


@pytest.mark.parametrize(
    "args, message",
    [
        (["inertia", "--load", "huge"], "invalid choice: 'huge'"),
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
                "9",
            ],
            "exceeds what the muscle holds",
        ),
        (
            [
                "stretch",
                "--muscle",
                "fpl",
                "--amplitude-deg",
                "nan",
                "--duration-ms",
                "9",
                "--activation",
                "0.5",
            ],
            "--amplitude-deg must be in [0.001, 30]",
        ),
        (
            [
                "stretch",
                "--muscle",
                "fpl",
                "--amplitude-deg",
                "1e-300",
                "--duration-ms",
                "9",
                "--torque-Nm",
                "0.75",
            ],
            "--amplitude-deg must be in [0.001, 30], got 1e-300",
        ),
        (
            ["isometric", "--stim", "x.csv", "--emg-max", "1e6"],
            "argument --emg-max: must be at most 10 V (an amplifier's output range",
        ),
        (["isometric", "--muscle", "xyz", "--preset", "slow"], "invalid choice: 'xyz'"),
    ],
)
def test_bad_options_exit_2(tmp_path, args, message):
    proc = run_cli(*args, "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    assert message in proc.stderr
    assert not (tmp_path / "o" / "summary.json").exists()


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_is_a_bar_on_a_terminal_and_plain_lines_elsewhere(monkeypatch, capsys):
    from forearm_sim import cli as c
    from forearm_sim.reporting.report import DONE

    step = c._steps(2)  # pytest's stderr is not a terminal
    for name in ("first", "second", DONE):
        step(name)
    lines = capsys.readouterr().err.splitlines()
    assert [ln.split("] ")[1] for ln in lines] == ["first", "second", DONE]
    assert all(re.fullmatch(r"\[ *\d+\.\d s\] \w+", ln) for ln in lines), lines

    update = c._counter("stiffness protocol", "trial")
    for k in range(1, 21):
        update(k, 20)
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 11 and lines[-1].startswith("stiffness protocol: 20/20 trials (")

    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    step = c._steps(2)
    step("first")
    step("second")
    assert "first" in term.getvalue() and "1/2" in term.getvalue()
    step(DONE)
    bar = term.getvalue()
    assert "\r" in bar and "2/2" in bar and not re.search(r"^\[ *\d+\.\d s\]", bar, re.M)


def test_every_option_says_its_default_and_numeric_ones_their_range():
    """Issue 11: a help line per option, with its default (when it has one) and, for a
    number, its valid range."""
    import argparse

    from forearm_sim.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    checked = 0
    for command, p in sub.choices.items():
        for a in p._actions:
            if not a.option_strings or a.dest == "help":
                continue
            flag, text = f"{command} {a.option_strings[-1]}", a.help or ""
            assert text, f"{flag} has no help"
            if a.default not in (None, False, argparse.SUPPRESS) and not a.required:
                assert "default" in text.lower(), f"{flag}: help does not give the default"
            if a.type in (float, int):
                marks = ("range", "> 0", ">= ", "in (", "in [", "0-", "positive")
                assert any(m in text for m in marks), f"{flag}: help gives no range"
            checked += 1
    assert checked > 40


@pytest.mark.parametrize(
    "args", [["--version"], ["--help"], ["isometric", "--help"], ["estimate", "--help"]]
)
def test_parsing_the_command_line_imports_no_heavy_module(args):
    """Issue 21: --version, --help and option refusals answer at once; numba, scipy's
    signal/stats/integrate and MuJoCo are imported only by the code that needs them
    (``forearm-sim bench`` reports cli_startup_s)."""
    code = (
        "import sys\n"
        "from forearm_sim.cli import main\n"
        "try:\n"
        f"    main({args!r})\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = ('numba', 'scipy.signal', 'scipy.stats', 'scipy.integrate', 'mujoco')\n"
        "print(sorted(m for m in heavy if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tempfile.gettempdir()
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout


def test_every_command_has_a_description_and_an_example_that_parses():
    """Issue 21: ``forearm-sim CMD --help`` says what the command does and shows one
    command line, which the parser takes as written."""
    import argparse
    import shlex

    from forearm_sim.cli import EXAMPLES, build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert set(EXAMPLES) == set(sub.choices)
    for name, p in sub.choices.items():
        assert p.description and p.description.endswith("."), name
        assert EXAMPLES[name] in p.format_help(), name
        args = shlex.split(EXAMPLES[name])
        assert args[:2] == ["forearm-sim", name]
        parser.parse_args(args[1:])  # exits (and fails the test) on a bad example


# --- Hostile inputs (issue 22) ---------------------------------------------------------


@pytest.mark.parametrize("bad", ["0", "100", "-5", "inf", "nan", "5,x"])
def test_sensitivity_changes_are_refused_naming_the_option(tmp_path, bad):
    proc = run_cli("sensitivity", "--changes", bad, "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    assert "argument --changes: each change must be a number of % in (0, 100)" in proc.stderr
    assert not (tmp_path / "o").exists()


def test_an_impossible_change_names_its_parameter_and_a_zero_stimulation_is_refused(
    tmp_path, capsys
):
    from conftest import cli_in_process

    rc, err = cli_in_process(capsys, "sensitivity", "--changes", "99.9999", "--out", tmp_path / "o")
    assert rc == 2 and "changed by -99.9999 %: muscle step failed" in err
    assert "np.float64" not in err
    zeros = tmp_path / "zeros.csv"
    zeros.write_text("time_s,stimulation\n0,0\n0.1,0\n0.2,0\n")
    rc, err = cli_in_process(capsys, "sensitivity", "--stim", zeros, "--out", tmp_path / "o")
    assert rc == 2 and "the base contraction produces no force" in err
    assert not (tmp_path / "o").exists()


def test_a_closed_pipe_ends_quietly_as_sigpipe():
    """``forearm-sim info | head -1``, made deterministic: all of info fits in a pipe's
    buffer, so it could finish before head closed its end (exit 0). Here the reader's end
    is closed before the CLI starts, so its first write finds no reader."""
    import os

    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "forearm_sim.cli", "info"],
            stdout=write, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
    finally:
        os.close(write)
    assert (proc.returncode, proc.stderr) == (141, "")  # 128 + SIGPIPE, no message


def test_a_run_too_long_for_the_memory_budget_is_refused_before_it_starts(tmp_path, capsys):
    """A 2-row trace spanning 1e5 s (allowed by --max-duration 1e6) would need 18 GiB of
    series at 0.5 ms steps: refused naming the budget's option, nothing written."""
    from conftest import cli_in_process

    from forearm_sim import budget
    from forearm_sim.coupling.simulation import Rig, run

    long = tmp_path / "long.csv"
    long.write_text("time_s,stimulation\n0,0\n100000,0.5\n")
    for command in ("isometric", "sensitivity"):
        rc, err = cli_in_process(
            capsys, command, "--stim", long, "--max-duration", "1e6", "--out", tmp_path / "o"
        )
        assert rc == 2 and "over the 4 GiB budget for a run's series" in err, err
        assert "(--max-memory-gb)" in err
    assert not (tmp_path / "o").exists()
    assert budget.limit() == budget.DEFAULT_BYTES  # the option was not given
    rig = Rig.thumb(load="medium", timestep=1e-9)
    try:
        with pytest.raises(ValueError, match=r"a 1 s run at dt = 1e-09 s: 1000000002 steps"):
            run(rig, 1.0, stimulation={"fpl": lambda t: 0.5})
    finally:
        rig.close()
