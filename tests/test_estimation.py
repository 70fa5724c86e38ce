"""Estimation (issue 19): virtual subjects recorded into session files and estimated back.

Tolerances are the issue's: Po within 2 %, Hill's a and b within 10 %, the F-L end points
within 0.03 of FL, the MVC torque peak within 0.02 rad, the SECf stiffness at each hold
within 15 % (of the subject's true SECf law at the hold's true activation).
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import cli_in_process

from forearm_sim import registry
from forearm_sim.errors import InputFileError
from forearm_sim.experiments import estimation, stiffness, subject
from forearm_sim.experiments.mujoco_runs import quick_release
from forearm_sim.io.muscle_file import read_muscle_file
from forearm_sim.io.session import read_session
from forearm_sim.muscle import curves
from forearm_sim.muscle.variation import with_changes

SUBJECTS = {
    "default": {},
    "po+20%": {"max_isometric_force": 0.2},
    "a-30%": {"hill_a": -0.3},
    "b+25%": {"hill_b": 0.25},
    "secf*0.6": {"k_secf": -0.4},
}


class _Sessions(dict):
    """Subject name -> session folder, each recorded when first asked for (a test of one
    subject does not wait for the other four)."""

    def __init__(self, tmp_path_factory):
        super().__init__()
        self.factory = tmp_path_factory

    def __missing__(self, name):
        folder = self.factory.mktemp(name.replace("%", "pct").replace("*", "x"))
        subject.write_session(folder, changes=SUBJECTS[name], seed=list(SUBJECTS).index(name))
        self[name] = folder
        return folder


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """Each subject's session folder (2 kHz, torque noise 2 mN m, angle 0.022 deg)."""
    return _Sessions(tmp_path_factory)


def _truth(changes):
    base = registry.muscle("fpl").musculotendon()
    muscle = with_changes(base, changes, relative=True) if changes else base
    return estimation.true_values(muscle, stiffness.TORQUES)


@pytest.mark.parametrize("name", list(SUBJECTS))
def test_round_trip_recovers_the_subject_within_the_issues_tolerances(sessions, name):
    result = estimation.estimate(read_session(sessions[name]), bootstrap=50)
    truth = _truth(SUBJECTS[name])
    est = {e.name: e.value for e in result.entries}
    assert est["max_isometric_force"] == pytest.approx(truth["max_isometric_force"], rel=0.02)
    assert est["hill_a"] == pytest.approx(truth["hill_a"], rel=0.10)
    assert est["hill_b"] == pytest.approx(truth["hill_b"], rel=0.10)
    for key in ("fl_at_0deg", "fl_at_60deg"):
        assert abs(est[key] - truth[key]) < 0.03, key
    assert abs(est["mvc_peak_angle_rad"] - truth["mvc_peak_angle_rad"]) < 0.02
    holds = [k for k in truth if k.startswith("secf_stiffness_at_hold")]
    assert len(holds) == 3
    for key in holds:
        assert est[key] == pytest.approx(truth[key], rel=0.15), key
    # The muscle carries the estimates, with provenance "estimated", in the base's body.
    p = result.params
    assert p.max_isometric_force == est["max_isometric_force"]
    assert p.notes["hill_a"].provenance.value == "estimated"
    assert p.notes["tendon_slack_length"].provenance.value == "stated"
    base = registry.muscle("fpl").musculotendon()
    assert p.mtu_reference_length == base.reference_mtu_length()


def test_the_static_window_is_biased_and_the_simulated_correction_removes_it(sessions):
    """The raw static-window stiffness recovers ~2/3 of the SECf law (the CC yields); the
    corrected one is within 5 % of it at every hold."""
    result = estimation.estimate(read_session(sessions["default"]), bootstrap=0)
    truth = _truth({})
    for e in result.entries:
        if e.name.startswith("secf_stiffness_at_hold"):
            assert 0.5 < e.raw / truth[e.name] < 0.8, e
            assert e.value == pytest.approx(truth[e.name], rel=0.05), e


def test_every_estimate_has_an_interval_that_holds_it(sessions):
    result = estimation.estimate(read_session(sessions["default"]), bootstrap=100)
    for e in result.entries:
        assert math.isfinite(e.ci_low) and math.isfinite(e.ci_high), e.name
        assert e.ci_low <= e.value <= e.ci_high, e
        assert e.n_trials > 0


def test_cli_subject_then_estimate_round_trips_through_files(tmp_path, capsys):
    session, out = tmp_path / "session", tmp_path / "est"
    rc, err = cli_in_process(
        capsys,
        "subject",
        "--out",
        session,
        "--changes",
        "max_isometric_force=0.2,hill_b=0.25",
        "--seed",
        "3",
    )
    assert rc == 0, err
    assert (session / "trials.csv").is_file() and (session / "manifest.json").is_file()
    rc, err = cli_in_process(capsys, "estimate", session, "--out", out, "--bootstrap", "20")
    assert rc == 0, err
    for f in (
        "muscle.toml",
        "estimate.json",
        "report.md",
        "manifest.json",
        "fig2_1_force_length.png",
        "fig2_3_force_velocity.png",
        "fig2_6_stiffness_force.png",
        "fig2_9_secf_activation.png",
    ):
        assert (out / f).is_file(), f
    entries = json.loads((out / "estimate.json").read_text())["estimates"]
    names = {e["name"] for e in entries}
    assert {
        "max_isometric_force",
        "hill_a",
        "hill_b",
        "secf_stiffness_gain",
        "mvc_peak_angle_rad",
    } <= names
    for e in entries:
        assert set(e) >= {"name", "value", "unit", "ci_low", "ci_high", "method", "n_trials"}
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["inputs"]) == 204  # trials.csv and its 203 trial files
    muscle = read_muscle_file(out / "muscle.toml")
    assert muscle.max_isometric_force == pytest.approx(161.3 * 1.2, rel=0.02)
    assert muscle.hill_b == pytest.approx(0.375, rel=0.10)
    # The subject's muscle drives the other commands.
    rc, err = cli_in_process(
        capsys,
        "isometric",
        "--muscle-file",
        out / "muscle.toml",
        "--preset",
        "slow",
        "--out",
        tmp_path / "iso",
    )
    assert rc == 0, err
    peak = json.loads((tmp_path / "iso" / "summary.json").read_text())["peak_force_N"]
    rc, err = cli_in_process(capsys, "isometric", "--preset", "slow", "--out", tmp_path / "iso0")
    base_peak = json.loads((tmp_path / "iso0" / "summary.json").read_text())["peak_force_N"]
    assert peak / base_peak == pytest.approx(1.2, rel=0.02)


def test_quick_release_reads_the_muscle_torque_at_peak_velocity_and_its_trough_lies_on_fv():
    """At peak velocity the acceleration is 0, so the transducer reads F r; at the force's
    trough dF/dt = 0, so the joint's velocity is the CC's and (F, V) is on the F-V law."""
    r = quick_release(activation=0.54, start_angle_deg=30.0, step_torque_nm=0.55)
    c, s = r.columns, r.summary
    k = int(np.argmin(np.abs(c["time_s"] - s["time_of_peak_velocity_s"])))
    assert c["transducer_torque_Nm"][k] == pytest.approx(c["fpl_force_N"][k] * 0.0086, rel=1e-3)
    after = c["time_s"] > 0.06
    j = np.flatnonzero(after)[np.argmin(c["fpl_force_N"][after])]
    v_joint = 0.0086 * c["ip_velocity_rad_s"][j]
    v_cc = -np.gradient(c["fpl_cc_length_m"], c["time_s"])[j]
    assert v_joint == pytest.approx(v_cc, rel=0.02)
    mt = registry.muscle("fpl").musculotendon()
    p = mt.params
    po_eff = (
        c["fpl_activation"][j]
        * mt.force_length_factor(c["fpl_cc_length_m"][j], c["fpl_mtu_length_m"][j])
        * p.max_isometric_force
    )
    f = curves.force_velocity(-v_cc, po_eff, p.hill_a, p.hill_b, p.eccentric_saturation)[0]
    assert f == pytest.approx(c["fpl_force_N"][j], rel=1e-3)


def test_the_thesis_fig2_6_lines_give_a_steeper_secf_law_than_its_fig2_9():
    """docs/estimation.md, "The thesis's own numbers": the fitted law goes through the lines' mean
    values and is kg 123.6 Po/m, e 0.678, against the thesis's 157.82 and 0.399."""
    fit = estimation.thesis_secf_fit()
    kg, e = fit["fits_per_Po"]["all"]
    assert kg == pytest.approx(123.6, abs=0.5)
    assert e == pytest.approx(0.678, abs=0.01)
    assert fit["thesis_per_Po"] == (157.82, 0.399)


# --- Bad sessions: exit 2, a message naming the place, nothing written --------------------


@pytest.fixture
def copy(sessions, tmp_path):
    dst = tmp_path / "s"
    shutil.copytree(sessions["default"], dst)
    return dst


def _edit_index(folder: Path, fn):
    lines = (folder / "trials.csv").read_text().splitlines()
    (folder / "trials.csv").write_text("\n".join(fn(lines)) + "\n")


def _refused(capsys, tmp_path, folder, *expected):
    out = tmp_path / "out"
    rc, err = cli_in_process(capsys, "estimate", folder, "--out", out, "--bootstrap", "0")
    assert rc == 2, err
    for text in expected:
        assert text in err, err
    assert not out.exists()
    return err


def test_a_missing_trial_file_is_named_with_its_row(copy, capsys, tmp_path):
    (copy / "mvc_30deg.csv").unlink()
    line = next(
        i
        for i, s in enumerate((copy / "trials.csv").read_text().splitlines(), 1)
        if s.startswith("mvc_30deg,")
    )
    _refused(
        capsys,
        tmp_path,
        copy,
        "trials.csv",
        f"line {line}",
        "column 'file'",
        "'mvc_30deg.csv' does not exist",
    )


def test_an_unknown_protocol_is_named(copy, capsys, tmp_path):
    _edit_index(
        copy,
        lambda ls: [
            s.replace(",mvc,", ",maximal,", 1) if s.startswith("mvc_00deg,") else s for s in ls
        ],
    )
    _refused(
        capsys, tmp_path, copy, "trials.csv", "column 'protocol'", "unknown protocol 'maximal'"
    )


def test_torque_of_the_wrong_sign_is_refused(copy, capsys, tmp_path):
    f = copy / "mvc_30deg.csv"
    lines = f.read_text().splitlines()
    rows = [lines[0], lines[1]] + [
        ",".join([c.split(",")[0], c.split(",")[1], str(-float(c.split(",")[2])), c.split(",")[3]])
        for c in lines[2:]
    ]
    f.write_text("\n".join(rows) + "\n")
    _refused(capsys, tmp_path, copy, "mvc_30deg.csv", "column 'torque_Nm'", "sign reversed")


def test_a_stretch_that_moved_other_than_stated_is_refused(copy, capsys, tmp_path):
    _edit_index(
        copy,
        lambda ls: [
            s.replace(",3.0,9.0,", ",10.0,9.0,", 1)
            if s.startswith("st_0.25Nm_03deg_stretch_1,")
            else s
            for s in ls
        ],
    )
    _refused(
        capsys,
        tmp_path,
        copy,
        "trials.csv",
        "column 'amplitude_deg'",
        "says 10 deg, but the joint moved 2.99 deg",
    )


def test_time_that_goes_back_is_refused_with_its_line(copy, capsys, tmp_path):
    f = copy / "qr_0.75Nm_30deg_0.60.csv"
    lines = f.read_text().splitlines()
    lines[10], lines[11] = lines[11], lines[10]
    f.write_text("\n".join(lines) + "\n")
    _refused(
        capsys, tmp_path, copy, "qr_0.75Nm_30deg_0.60.csv", "line 12", "column 'time_s'", "increase"
    )


def test_quick_releases_at_one_effort_cannot_separate_a_from_b(copy, capsys, tmp_path):
    _edit_index(copy, lambda ls: [s for s in ls if not s.startswith(("qr_0.25", "qr_1.25"))])
    _refused(
        capsys, tmp_path, copy, "protocol quick-release", "2 activation levels", "1 such level"
    )


def test_too_few_mvc_angles_are_refused(copy, capsys, tmp_path):
    keep = ("mvc_00deg", "mvc_30deg", "mvc_60deg")
    _edit_index(copy, lambda ls: [s for s in ls if not s.startswith("mvc_") or s.startswith(keep)])
    _refused(capsys, tmp_path, copy, "protocol mvc", "3 distinct IP angles", "at least 5")


def test_the_session_reader_names_the_folder_when_there_is_no_index(tmp_path):
    with pytest.raises(InputFileError, match="trials.csv: missing"):
        read_session(tmp_path)


def test_subject_refuses_an_unknown_parameter_before_running(capsys, tmp_path):
    rc, err = cli_in_process(capsys, "subject", "--out", tmp_path / "s", "--changes", "hill_c=0.1")
    assert rc == 2 and "unknown parameter 'hill_c'" in err
    assert not (tmp_path / "s").exists()


def _rewrite(path: Path, fn):
    """Rewrites a trial CSV's data rows (a list of float lists) through ``fn``."""
    lines = path.read_text().splitlines()
    header = lines[0]
    rows = [[float(c) for c in s.split(",")] for s in lines[1:]]
    rows = fn(header.split(","), rows)
    path.write_text("\n".join([header, *(",".join(repr(c) for c in r) for r in rows)]) + "\n")


def _set_cell(folder: Path, trial: str, column: str, value: str):
    def fn(lines):
        names = lines[1].split(",")
        out = []
        for s in lines:
            cells = s.split(",")
            if cells[0] == trial:
                cells[names.index(column)] = value
            out.append(",".join(cells))
        return out

    _edit_index(folder, fn)


def test_bootstrap_0_writes_an_estimate_without_intervals(sessions, tmp_path, capsys):
    out = tmp_path / "out"
    rc, err = cli_in_process(
        capsys, "estimate", sessions["default"], "--out", out, "--bootstrap", "0"
    )
    assert rc == 0, err
    data = json.loads((out / "estimate.json").read_text())
    assert all(e["ci_low"] is None and e["ci_high"] is None for e in data["estimates"])
    assert any("no confidence intervals" in n for n in data["notes"])


def test_a_session_recorded_in_radians_is_refused(copy, capsys, tmp_path):
    for f in copy.glob("mvc_*.csv"):
        _rewrite(f, lambda h, rows: [[r[0], math.radians(r[1]), *r[2:]] for r in rows])
    _refused(capsys, tmp_path, copy, "column 'start_angle_deg'", "are the file's angles in radians")


def test_a_late_release_time_is_refused(copy, capsys, tmp_path):
    _set_cell(copy, "qr_0.75Nm_30deg_0.60", "release_s", "0.062")  # the step is at 0.05 s
    _refused(capsys, tmp_path, copy, "column 'release_s'", "no steady hold", "torque changes by")


def test_a_step_the_data_do_not_show_is_refused(copy, capsys, tmp_path):
    _set_cell(copy, "qr_0.75Nm_30deg_0.90", "step_torque_Nm", "0.05")  # it went to 0.675
    _refused(capsys, tmp_path, copy, "column 'step_torque_Nm'", "changes by")


def test_a_direction_against_the_step_is_refused(copy, capsys, tmp_path):
    _set_cell(copy, "qr_0.75Nm_30deg_0.60", "direction", "eccentric")
    _refused(capsys, tmp_path, copy, "column 'step_torque_Nm'", "a eccentric step goes above")


def test_a_stretch_that_went_the_other_way_is_refused(copy, capsys, tmp_path):
    _set_cell(copy, "st_0.75Nm_05deg_stretch_1", "direction", "release")
    _refused(capsys, tmp_path, copy, "column 'direction'", "a release of FPL flexes", "extended")


def test_relaxed_applies_to_stretches_only(copy, capsys, tmp_path):
    _set_cell(copy, "qr_0.75Nm_30deg_0.60", "relaxed", "yes")
    _refused(capsys, tmp_path, copy, "column 'relaxed'", "applies to quick-stretch trials")


def test_uneven_sampling_is_refused(copy, capsys, tmp_path):
    f = copy / "qr_0.75Nm_30deg_0.60.csv"
    _rewrite(f, lambda h, rows: rows[:100] + rows[101:])
    _refused(capsys, tmp_path, copy, "qr_0.75Nm_30deg_0.60.csv", "column 'time_s'", "not uniform")


def test_a_file_too_short_for_its_protocol_is_refused(copy, capsys, tmp_path):
    f = copy / "qr_0.75Nm_30deg_0.60.csv"
    _rewrite(f, lambda h, rows: rows[:120])  # ends 10 ms after the step
    _refused(
        capsys, tmp_path, copy, "column 'release_s'", "must cover 20 ms of hold", "50 ms after"
    )


def test_a_hold_above_the_mvc_is_refused(copy, capsys, tmp_path):
    name = "qr_1.25Nm_30deg_0.60"
    _rewrite(copy / f"{name}.csv", lambda h, rows: [[r[0], r[1], 1.5 * r[2], r[3]] for r in rows])
    row = next(s for s in (copy / "trials.csv").read_text().splitlines() if s.startswith(name))
    cells = row.split(",")
    _set_cell(copy, name, "hold_torque_Nm", repr(1.5 * float(cells[4])))
    _set_cell(copy, name, "step_torque_Nm", repr(1.5 * float(cells[5])))
    _refused(capsys, tmp_path, copy, "of the MVC torque there", "cannot exceed the maximal")


def test_trial_files_stay_inside_the_session_and_are_used_once(copy, capsys, tmp_path):
    _set_cell(copy, "mvc_30deg", "file", "../elsewhere.csv")
    _refused(capsys, tmp_path, copy, "column 'file'", "not inside the session folder")
    _set_cell(copy, "mvc_30deg", "file", "mvc_36deg.csv")
    _refused(capsys, tmp_path, copy, "column 'file'", "is the file of trial 'mvc_30deg'")


@pytest.mark.parametrize(
    "case, expected",
    [
        ("nan", ("mvc_30deg.csv", "column 'torque_Nm'", "not a finite number")),
        ("empty index", ("trials.csv", "is empty")),
        ("one row", ("mvc_30deg.csv", "needs at least 2 samples")),
        ("missing column", ("mvc_30deg.csv", "torque_Nm")),
        ("duplicate name", ("trials.csv", "column 'trial'", "used twice")),
    ],
)
def test_malformed_sessions_name_the_place(copy, capsys, tmp_path, case, expected):
    f = copy / "mvc_30deg.csv"
    if case == "nan":
        text = f.read_text().splitlines()
        cells = text[50].split(",")
        cells[2] = "nan"
        text[50] = ",".join(cells)
        f.write_text("\n".join(text) + "\n")
    elif case == "empty index":
        (copy / "trials.csv").write_text("")
    elif case == "one row":
        f.write_text("\n".join(f.read_text().splitlines()[:2]) + "\n")
    elif case == "missing column":
        f.write_text(
            "\n".join(",".join(s.split(",")[:2]) for s in f.read_text().splitlines()) + "\n"
        )
    else:
        _edit_index(copy, lambda ls: [*ls, next(s for s in ls if s.startswith("mvc_30deg,"))])
    err = _refused(capsys, tmp_path, copy, *expected)
    assert "line" in err or case in ("empty index", "missing column"), err


def test_sto_trial_files_and_no_tachometer_give_the_same_estimate(sessions, tmp_path):
    """The quick releases as OpenSim .sto files without velocity_deg_s (the velocity from
    the angle's derivative): Hill's a and b still within 10 %."""
    from forearm_sim.io.output import write_sto
    from forearm_sim.io.tables import read_table

    dst = tmp_path / "s"
    shutil.copytree(sessions["default"], dst)
    lines = (dst / "trials.csv").read_text().splitlines()
    out = []
    for s in lines:
        if s.startswith("qr_"):
            name = s.split(",")[1]
            t = read_table(
                dst / name,
                required=("time_s", "angle_deg", "torque_Nm"),
                optional=("velocity_deg_s",),
            )
            cols = {
                "time": t.columns["time_s"],
                "angle_deg": t.columns["angle_deg"],
                "torque_Nm": t.columns["torque_Nm"],
            }
            write_sto(
                dst / name.replace(".csv", ".sto"), {"time_s": cols.pop("time"), **cols}, name=name
            )
            (dst / name).unlink()
            s = s.replace(name, name.replace(".csv", ".sto"))
        out.append(s)
    (dst / "trials.csv").write_text("\n".join(out) + "\n")
    result = estimation.estimate(read_session(dst), bootstrap=0)
    truth = _truth({})
    est = {e.name: e.value for e in result.entries}
    assert est["hill_a"] == pytest.approx(truth["hill_a"], rel=0.10)
    assert est["hill_b"] == pytest.approx(truth["hill_b"], rel=0.10)


# --- Issue 29: hostile sessions, round three ------------------------------------------------


def _index_lines(folder: Path) -> dict[str, int]:
    """Trial name -> its line in trials.csv."""
    lines = (folder / "trials.csv").read_text().splitlines()
    return {s.split(",")[0]: i for i, s in enumerate(lines, 1) if s and not s.startswith("#")}


def _estimate_rc(capsys, folder, out, *args):
    return cli_in_process(capsys, "estimate", folder, "--out", out, "--bootstrap", "0", *args)


def test_an_mvc_cut_short_while_its_torque_still_rises_is_refused(copy, capsys, tmp_path):
    """Half of a 0.7 s MVC ends at 0.35 s, 1.6 % below the plateau and still rising: it was
    accepted and moved Hill's a and b through the F-L fit."""
    f = copy / "mvc_30deg.csv"
    lines = f.read_text().splitlines()
    f.write_text("\n".join(lines[: len(lines) // 2]) + "\n")
    _refused(
        capsys,
        tmp_path,
        copy,
        "mvc_30deg.csv",
        "column 'torque_Nm'",
        "still rising at the end of the recording",
        "cut short",
    )


def _one_trial(copy: Path, folder: Path, trial: str) -> Path:
    """``folder`` made a session of ``copy``'s trial ``trial`` alone (its file, its row)."""
    lines = (copy / "trials.csv").read_text().splitlines()
    header = next(s for s in lines if s.startswith("trial,"))
    row = next(s for s in lines if s.startswith(f"{trial},"))
    folder.mkdir()
    (folder / "trials.csv").write_text(f"{header}\n{row}\n")
    shutil.copy(copy / row.split(",")[1], folder)
    return folder / row.split(",")[1]


def _wobbled(path: Path, amplitude: float, hz: float, phase: float) -> None:
    """The torque of ``path`` times 1 + amplitude sin(2 pi hz t + phase)."""
    _rewrite(
        path,
        lambda h, rows: [
            [r[0], r[1], r[2] * (1 + amplitude * math.sin(2 * math.pi * hz * r[0] + phase)), r[3]]
            for r in rows
        ],
    )


def test_an_mvc_whose_effort_wobbles_reads_at_any_phase_and_frequency(copy, tmp_path):
    """Real MVCs fluctuate by a few percent. The plateau check (1 % over 0.1 s) refused a
    whole MVC wobbling by +-1.5 % at 2 Hz ("1.7 % above the 100 ms before"); every
    +-2.5 % wobble at 1-4 Hz, at any phase, must read."""
    one = tmp_path / "one"
    path = _one_trial(copy, one, "mvc_30deg")
    original = path.read_text()
    cases = [(0.015, 2.0, 4.99)] + [
        (0.025, hz, phase)
        for hz in (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)
        for phase in np.linspace(0, 2 * math.pi, 12, endpoint=False)
    ]
    for amplitude, hz, phase in cases:
        path.write_text(original)
        _wobbled(path, amplitude, hz, phase)
        (trial,) = read_session(one).trials  # raises on a refusal
        assert trial.name == "mvc_30deg"


def test_the_reported_wobbling_mvc_is_estimated(copy, capsys, tmp_path):
    """The reviewer's case through estimate: mvc_30deg.csv times
    1 + 0.015 sin(2 pi 2 t + 4.99) was refused as cut short."""
    _wobbled(copy / "mvc_30deg.csv", 0.015, 2.0, 4.99)
    rc, err = _estimate_rc(capsys, copy, tmp_path / "out")
    assert rc == 0, err


def test_a_slower_muscles_short_mvc_is_refused_naming_both_causes(copy, capsys, tmp_path):
    """`subject --changes hill_b=-0.8` (a slower muscle) records 0.7 s MVCs too short for
    it to reach its plateau: at 990b7a4 its session was estimated with Po 10 % low; it is
    refused, and the message may not blame a cut recording alone."""
    from forearm_sim.io.output import write_csv

    base = registry.muscle("fpl").musculotendon()
    changes = subject._absolute(base, {"hill_b": -0.8})  # as subject.write_session
    rec = subject.mvc_trial(30.0, changes=changes)
    rng = np.random.default_rng(0)
    write_csv(copy / "mvc_30deg.csv", subject._measured(rec, rng, subject.NOISE_TORQUE_NM))
    _refused(
        capsys,
        tmp_path,
        copy,
        "mvc_30deg.csv",
        "column 'torque_Nm'",
        "still rising at the end of the recording",
        "the MVC did not reach its plateau: the recording was cut short, or the contraction "
        "was too short for this muscle",
    )


def test_a_trial_file_cut_mid_line_is_refused_as_cut_short(copy, capsys, tmp_path):
    f = copy / "qr_0.75Nm_30deg_0.60.csv"
    text = f.read_text()
    n_lines = len(text.splitlines())
    last = text.rstrip("\n").rfind("\n") + 1  # the last line's first character
    second_comma = text.index(",", text.index(",", last) + 1)
    f.write_text(text[: second_comma + 4])  # within the third cell, no line end
    _refused(
        capsys,
        tmp_path,
        copy,
        "qr_0.75Nm_30deg_0.60.csv",
        f"line {n_lines}",
        "has 3 cells, expected 4",
        "ends mid-line",
        "cut short",
    )


def test_a_trial_file_without_a_final_line_end_reads_whole(copy):
    """A missing final newline alone is common (editors, some loggers) and legitimate."""
    f = copy / "qr_0.75Nm_30deg_0.60.csv"
    text = f.read_text()
    f.write_text(text.rstrip("\n"))
    trial = next(t for t in read_session(copy).trials if t.name == "qr_0.75Nm_30deg_0.60")
    assert trial.time.size == len(text.splitlines()) - 1


@pytest.mark.parametrize("how", ["./", "sub/../", "symlink", "hardlink"])
def test_one_recording_named_by_two_rows_is_refused_naming_both(copy, capsys, tmp_path, how):
    """A repeat pointed at an earlier repeat's file counted that recording twice."""
    first, second = "st_0.25Nm_03deg_stretch_1", "st_0.25Nm_03deg_stretch_2"
    if how.endswith("/"):
        (copy / "sub").mkdir()
        _set_cell(copy, second, "file", f"{how}{first}.csv")
    else:
        link = copy / "link.csv"
        if how == "symlink":
            link.symlink_to(copy / f"{first}.csv")
        else:
            link.hardlink_to(copy / f"{first}.csv")
        _set_cell(copy, second, "file", "link.csv")
    lines = _index_lines(copy)
    _refused(
        capsys,
        tmp_path,
        copy,
        f"trials.csv, line {lines[second]}, column 'file'",
        f"is the file of trial {first!r} (line {lines[first]})",
        "one file per trial",
    )


def test_a_copy_of_one_recording_over_another_is_refused_naming_both(copy, capsys, tmp_path):
    """`cp` of a trial file over another is one recording twice, yet another inode."""
    first, second = "st_0.25Nm_03deg_stretch_1", "st_0.25Nm_03deg_stretch_2"
    shutil.copyfile(copy / f"{first}.csv", copy / f"{second}.csv")
    lines = _index_lines(copy)
    _refused(
        capsys,
        tmp_path,
        copy,
        f"trials.csv, line {lines[second]}, column 'file'",
        f"trial file '{second}.csv' has the same contents as trial {first!r}'s "
        f"(line {lines[first]})",
        "one recording per trial",
    )


def test_a_trials_csv_leading_out_of_the_session_is_refused(copy, capsys, tmp_path):
    """Trial files must resolve inside the session folder; its index must too (a link to
    a folder inside it reads)."""
    inside = copy / "meta" / "trials.csv"
    inside.parent.mkdir()
    (copy / "trials.csv").rename(inside)
    (copy / "trials.csv").symlink_to(inside)
    assert len(read_session(copy).trials) == 203
    outside = tmp_path / "elsewhere.csv"
    inside.rename(outside)
    (copy / "trials.csv").unlink()
    (copy / "trials.csv").symlink_to(outside)
    _refused(
        capsys,
        tmp_path,
        copy,
        f"{copy / 'trials.csv'}: leads out of the session folder (a link to {outside.resolve()})",
        "the index must lie inside the folder",
    )
    (copy / "trials.csv").unlink()
    (copy / "trials.csv").symlink_to("trials.csv")  # a loop: named, no traceback
    with pytest.raises(InputFileError, match="trials.csv"):
        read_session(copy)


def test_a_duplicated_column_in_trials_csv_is_refused(copy, capsys, tmp_path):
    """A second release_s 4 ms later silently replaced the first."""

    def fn(lines):
        out = []
        for s in lines:
            cells = s.split(",")
            if s.startswith("#"):
                extra = None
            elif cells[0] == "trial":
                extra = "release_s"
            else:
                extra = repr(float(cells[6]) + 0.004) if cells[6] else ""
            out.append(s if extra is None else f"{s},{extra}")
        return out

    _edit_index(copy, fn)
    _refused(
        capsys,
        tmp_path,
        copy,
        "trials.csv, line 2, column 'release_s'",
        "appears twice (columns 7 and 13)",
    )


def test_a_duplicated_column_in_a_trial_file_is_refused(copy, capsys, tmp_path):
    f = copy / "qr_0.75Nm_30deg_0.60.csv"
    lines = f.read_text().splitlines()
    lines = [f"{s},{s.split(',')[2]}" for s in lines]
    f.write_text("\n".join(lines) + "\n")
    _refused(
        capsys,
        tmp_path,
        copy,
        "qr_0.75Nm_30deg_0.60.csv, line 1, column 'torque_Nm'",
        "appears twice (columns 3 and 5)",
    )


@pytest.mark.parametrize(
    "trial, column, value, expected",
    [
        # The steps and ramps of the virtual session are at 0.05 s.
        ("qr_0.75Nm_30deg_0.60", "release_s", "0.02", "30.5 ms later"),  # 30 ms early
        ("qr_0.25Nm_10deg_1.05", "release_s", "0.035", "18.5 ms later"),  # the smallest step
        ("st_0.75Nm_05deg_stretch_1", "onset_s", "0.03", "20.0 ms later"),  # 20 ms early
    ],
)
def test_a_stated_start_the_movement_contradicts_is_refused(
    copy, capsys, tmp_path, trial, column, value, expected
):
    _set_cell(copy, trial, column, value)
    err = _refused(
        capsys,
        tmp_path,
        copy,
        f"trials.csv, line {_index_lines(copy)[trial]}, column '{column}'",
        f"{column} says {value} s, but the joint starts to move at",
        f"is {column} the time",
    )
    assert f" {expected}" in err, err


def test_the_movement_starts_at_the_stated_time_in_every_virtual_trial(sessions, tmp_path):
    """A correct release or onset must never be refused: every trial of the virtual session
    reads, its movement found within 5 ms of the stated time (the check allows 11 ms at
    2 kHz), and so does every trial of a copy with 10x its torque noise and 0.05 deg of
    angle noise (0-8 ms, within the check's tolerance and the onset's spread)."""
    from forearm_sim.io import session as session_io

    noisy = tmp_path / "noisy"
    shutil.copytree(sessions["default"], noisy)
    rng = np.random.default_rng(29)
    for f in noisy.glob("[qs][rt]_*.csv"):
        _rewrite(
            f,
            lambda h, rows: [
                [r[0], r[1] + rng.normal(0, 0.05), r[2] + rng.normal(0, 0.02), r[3]] for r in rows
            ],
        )
    for folder, within in ((sessions["default"], 0.005), (noisy, None)):
        s = read_session(folder)
        assert len(s.trials) == 203
        for tr in s.trials:
            if tr.protocol is session_io.Protocol.MVC:
                continue
            stated = tr.release_time if tr.release_time is not None else tr.onset
            onset = session_io.movement_onset(tr)
            allowed = within or session_io.ONSET_TOLERANCE_S + 0.001 + onset.spread
            assert onset.time == pytest.approx(stated, abs=allowed), tr.name


def test_estimate_takes_max_duration_for_a_long_trial(copy, capsys, tmp_path):
    """The refusal of a trial over 60 s names --max-duration, which estimate takes."""
    _rewrite(copy / "mvc_30deg.csv", lambda h, rows: [[100 * r[0], *r[1:]] for r in rows])
    _refused(capsys, tmp_path, copy, "mvc_30deg.csv", "column 'time_s'", "--max-duration")
    rc, err = _estimate_rc(capsys, copy, tmp_path / "long", "--max-duration", "100")
    assert rc == 0, err


def test_a_session_in_newton_millimetres_is_refused_as_a_unit_error(copy, capsys, tmp_path):
    """Torques 1000x too big leaked scipy's 'Initial guess is outside of provided bounds'."""
    for f in copy.glob("*_*.csv"):
        _rewrite(f, lambda h, rows: [[r[0], r[1], 1e3 * r[2], r[3]] for r in rows])

    def index(lines):
        out = []
        for s in lines:
            cells = s.split(",")
            if not s.startswith(("#", "trial,")):
                cells[4:6] = [repr(1e3 * float(c)) if c else "" for c in cells[4:6]]
            out.append(",".join(cells))
        return out

    _edit_index(copy, index)
    _refused(
        capsys,
        tmp_path,
        copy,
        "mvc_00deg.csv",
        "column 'torque_Nm'",
        "a human FPL's maximal torque at the IP joint is about 1-2 N m",
        "N mm",
    )


@pytest.mark.parametrize("mm, force", [("0.86", "1611 N"), ("86", "16.11 N")])
def test_an_implausible_moment_arm_is_refused_by_the_force_it_implies(
    sessions, capsys, tmp_path, mm, force
):
    """0.86 mm was refused as 'a total stiffness above the tendon's', 86 mm as 'the fit
    ends on its bound'."""
    out = tmp_path / "out"
    rc, err = _estimate_rc(capsys, sessions["default"], out, "--moment-arm-mm", mm)
    assert rc == 2 and not out.exists(), err
    assert f"over the moment arm {mm} mm implies a maximal force of {force}" in err, err
    assert "outside the range plausible for a human FPL (30-600 N" in err, err


def _scale_mvcs(folder: Path, factor: float) -> None:
    for f in folder.glob("mvc_*.csv"):
        _rewrite(f, lambda h, rows: [[r[0], r[1], factor * r[2], r[3]] for r in rows])


def _estimate_json(out: Path) -> dict:
    return json.loads((out / "estimate.json").read_text())


def test_a_po_outside_the_plausible_range_is_estimated_with_allow_implausible(
    copy, capsys, tmp_path
):
    """MVCs 4.5 times the subject's (6.2 N m, Po 725 N at 8.6 mm): refused, naming
    --allow-implausible, which reads the session as it is and notes the force."""
    _scale_mvcs(copy, 4.5)
    _refused(
        capsys,
        tmp_path,
        copy,
        "implies a maximal force of 725 N, outside the range plausible for a human FPL",
        "--allow-implausible reads the session as it is",
    )
    out = tmp_path / "allowed"
    rc, err = _estimate_rc(capsys, copy, out, "--allow-implausible")
    assert rc == 0, err
    result = _estimate_json(out)
    po = next(e["value"] for e in result["estimates"] if e["name"] == "max_isometric_force")
    assert po == pytest.approx(725, rel=0.02)
    assert any("725 N, outside" in n and "--allow-implausible" in n for n in result["notes"])


def test_torques_beyond_10_nm_are_read_with_allow_implausible(copy, capsys, tmp_path):
    """The 10 N m limit is a judgement (a unit error is likely), not an impossibility:
    --allow-implausible reads MVCs of 11 N m, in the library as in the CLI."""
    from forearm_sim.io.muscle_file import implausible_allowed

    _scale_mvcs(copy, 8.0)
    _refused(
        capsys,
        tmp_path,
        copy,
        "column 'torque_Nm'",
        "is beyond 10 N m",
        "--allow-implausible reads the session as it is",
    )
    with pytest.raises(InputFileError, match="is beyond 10 N m"):
        read_session(copy)
    assert len(read_session(copy, allow_implausible=True).trials) == 203
    with implausible_allowed():
        assert len(read_session(copy).trials) == 203
    rc, err = _estimate_rc(capsys, copy, tmp_path / "allowed", "--allow-implausible")
    assert rc == 0, err


@pytest.mark.parametrize("noise", [0.05, 0.2])
def test_a_session_too_noisy_to_read_is_refused_naming_the_noise(copy, capsys, tmp_path, noise):
    """25x the virtual torque noise (0.05 N m) was accepted with Hill's a 77 % high; 100x
    was refused as a hold that disagrees with hold_torque_Nm."""
    rng = np.random.default_rng(5)
    for f in copy.glob("qr_*.csv"):
        _rewrite(f, lambda h, rows: [[r[0], r[1], r[2] + rng.normal(0, noise), r[3]] for r in rows])
    first = next(n for n in _index_lines(copy) if n.startswith("qr_"))
    err = _refused(
        capsys,
        tmp_path,
        copy,
        f"trial {first!r}: the torque's noise in the hold before release_s is",
        "N m per sample",
        "of its hold (at most 15 %)",
    )
    assert "hold_torque_Nm says" not in err


def test_a_refused_protocol_gives_each_trials_reason(copy, capsys, tmp_path):
    """'10 trials gave no point' said nothing of why."""
    import re

    _edit_index(copy, lambda ls: [s for s in ls if not s.startswith(("qr_0.25", "qr_1.25"))])
    err = _refused(capsys, tmp_path, copy, "protocol quick-release", "1 such level")
    n = int(re.search(r"(\d+) of 24 trials gave no point", err).group(1))
    named = re.findall(r"'(qr_[^']+)' \(([^)]+)\)", err)
    assert 0 < n and len(named) == min(n, 5), err
    assert all(reason for _, reason in named), err


@pytest.fixture(scope="module")
def estimated(sessions, tmp_path_factory):
    """An estimate of the default subject, by the CLI (no bootstrap)."""
    from forearm_sim.cli import main

    out = tmp_path_factory.mktemp("estimated") / "out"
    assert main(["estimate", str(sessions["default"]), "--out", str(out), "--bootstrap", "0"]) == 0
    return out


def test_every_result_lists_each_trials_use_in_diagnostics_csv(estimated, sessions):
    import csv

    with open(estimated / "diagnostics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["trial"] for r in rows] == [t.name for t in read_session(sessions["default"]).trials]
    assert {r["used"] for r in rows} == {"yes", "no"}
    assert all(r["reason"] for r in rows)
    unused = [r for r in rows if r["used"] == "no"]
    assert {r["protocol"] for r in unused} == {"quick-release"}
    notes = json.loads((estimated / "estimate.json").read_text())["notes"]
    note = next(n for n in notes if "gave no F-V point" in n)
    assert note.startswith(f"protocol quick-release: {len(unused)} of 72 trials"), note


def test_the_docs_name_every_key_of_estimate_json(estimated):
    data = json.loads((estimated / "estimate.json").read_text())
    doc = (Path(__file__).parents[1] / "docs" / "estimation.md").read_text()
    bullet = doc[doc.index("* `estimate.json`") :].split("\n* `", 1)[0]
    assert isinstance(data, dict)
    for key in data:
        assert f"`{key}`" in bullet, key
    assert bullet.startswith("* `estimate.json`: an object"), bullet


def test_the_report_names_only_the_figures_written(copy, capsys, tmp_path):
    """Without stretches, fig2_6 and fig2_9 are not drawn, and report.md listed them."""
    import re

    _edit_index(copy, lambda ls: [s for s in ls if not s.startswith("st_")])
    out = tmp_path / "out"
    rc, err = _estimate_rc(capsys, copy, out)
    assert rc == 0, err
    named = set(re.findall(r"`([\w.]+\.(?:png|csv|json|toml))`", (out / "report.md").read_text()))
    assert "fig2_1_force_length.png" in named and "fig2_6_stiffness_force.png" not in named
    for name in named:
        assert (out / name).is_file(), name


def test_a_session_in_newton_millimetres_read_as_it_is_gets_no_scipy_message(
    copy, capsys, tmp_path
):
    """Every torque x1000 (N mm), read deliberately with --allow-implausible: scipy's
    "Initial guess is outside of provided bounds" (the base muscle's a below a Po 1000x
    larger) no longer leaks; the run ends in a result or in a refusal of ours."""
    for f in copy.glob("*.csv"):
        if f.name == "trials.csv":
            continue
        _rewrite(f, lambda h, rows: [[*r[:2], 1000 * r[2], *r[3:]] for r in rows])

    def scale(lines):
        k = next(i for i, s in enumerate(lines) if s.startswith("trial,"))  # the header
        header = lines[k].split(",")
        cols = [header.index(c) for c in ("hold_torque_Nm", "step_torque_Nm") if c in header]
        out = lines[: k + 1]
        for s in lines[k + 1 :]:
            cells = s.split(",")
            for i in cols:
                if cells[i]:
                    cells[i] = repr(1000 * float(cells[i]))
            out.append(",".join(cells))
        return out

    _edit_index(copy, scale)
    rc, err = _estimate_rc(capsys, copy, tmp_path / "o", "--allow-implausible")
    assert rc in (0, 2), err
    assert "Initial guess" not in err, err
