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


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """Each subject's session folder (2 kHz, torque noise 2 mN m, angle 0.022 deg)."""
    out = {}
    for k, (name, changes) in enumerate(SUBJECTS.items()):
        folder = tmp_path_factory.mktemp(name.replace("%", "pct").replace("*", "x"))
        subject.write_session(folder, changes=changes, seed=k)
        out[name] = folder
    return out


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
    _refused(capsys, tmp_path, copy, "column 'file'", "is also trial 'mvc_30deg'")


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
