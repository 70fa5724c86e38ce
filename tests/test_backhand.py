"""Backhand replay: bookkeeping, variants, resampling, readers, bad files, CLI."""

import json
import subprocess

import numpy as np
import pytest
from conftest import rerun_cli, run_cli
from numpy.testing import assert_allclose
from scipy import interpolate

from forearm_sim.experiments import backhand as bh


@pytest.fixture(scope="module")
def novice():
    return bh.builtin_stroke("novice")


@pytest.fixture(scope="module")
def novice_replays(novice):
    return bh.replay(novice)


def test_lengths_add_up_at_every_sample(novice_replays):
    for r in novice_replays.values():
        assert np.max(np.abs(r.tendon_length + r.fiber_length - r.mtu_length)) < 1e-9
        assert np.max(np.abs(r.cc_length + r.secf_stretch - r.fiber_length)) < 1e-9


def test_variants_hold_what_they_say(novice_replays):
    iso = novice_replays[bh.Variant.ISOMETRIC]
    assert np.ptp(iso.mtu_length) < 1e-12
    fe = novice_replays[bh.Variant.FLEXION_EXTENSION]
    assert np.ptp(fe.deviation) == 0 and np.ptp(fe.flexion) > 0.3
    dev = novice_replays[bh.Variant.DEVIATION]
    assert np.ptp(dev.flexion) == 0 and np.ptp(dev.deviation) > 0.2
    dyn = novice_replays[bh.Variant.DYNAMIC]
    assert_allclose(dyn.mtu_length[0], iso.mtu_length[0])


def test_builtin_strokes_match_their_calibration():
    # The EMG amplitude of each shipped stroke was scaled to these peaks (documented in
    # the files); a changed model must fail here and the strokes be regenerated.
    for group, peak in (("novice", 65.33), ("advanced", 89.9)):
        s = bh.replay(bh.builtin_stroke(group), [bh.Variant.DYNAMIC])[bh.Variant.DYNAMIC]
        assert_allclose(s.force.max(), peak, rtol=1e-3)
        assert s.impact == 1.0


def test_excursion_matches_r_theta(novice_replays):
    # E = r_ext θ_FE + r_RD θ_RD against the MuJoCo path: the capstans make it exact.
    for r in novice_replays.values():
        assert r.excursion_check_m < 1e-6
        assert_allclose(r.extension_arm, 15.0e-3, rtol=1e-3)
        assert_allclose(r.deviation_arm, 11.7e-3, rtol=1e-3)


def test_rest_is_the_neutral_length(novice_replays):
    r = novice_replays[bh.Variant.DYNAMIC]
    assert_allclose(r.rest_length, 0.296, rtol=1e-9)


def test_143_hz_and_1_khz_give_the_same_peak(novice):
    t = np.arange(novice.kin_time[0], novice.kin_time[-1], 1e-3)
    fine = bh.Stroke(
        kin_time=t,
        flexion=interpolate.PchipInterpolator(novice.kin_time, novice.flexion)(t),
        deviation=interpolate.PchipInterpolator(novice.kin_time, novice.deviation)(t),
        emg_time=t,
        emg=np.interp(t, novice.emg_time, novice.emg["ecrb"]),
        impact=novice.impact,
    )
    a = bh.replay(novice, [bh.Variant.DYNAMIC])[bh.Variant.DYNAMIC].force.max()
    b = bh.replay(fine, [bh.Variant.DYNAMIC])[bh.Variant.DYNAMIC].force.max()
    assert_allclose(a, b, rtol=0.01)


def test_different_rates_and_start_times_are_aligned(novice):
    t = np.arange(0.2, 1.5, 1 / 1000)
    late = bh.Stroke(
        kin_time=novice.kin_time,
        flexion=novice.flexion,
        deviation=novice.deviation,
        emg_time=t,
        emg=np.interp(t, novice.emg_time, novice.emg["ecrb"]),
        impact=1.0,
    )
    r = bh.replay(late, [bh.Variant.DYNAMIC])[bh.Variant.DYNAMIC]
    assert r.time[0] >= 0.2 - 1e-12 and r.time[-1] <= 1.5 + 1e-12


def write_mot(path, stroke, *, degrees=True):
    fe, dev = stroke.flexion, stroke.deviation
    if degrees:
        fe, dev = np.degrees(fe), np.degrees(dev)
    lines = [
        "stroke",
        "version=1",
        f"nRows={len(stroke.kin_time)}",
        "nColumns=3",
        f"inDegrees={'yes' if degrees else 'no'}",
        "endheader",
        "time\twrist_flex\twrist_dev",
    ]
    lines += [f"{t:.6f}\t{a:.10f}\t{b:.10f}" for t, a, b in zip(stroke.kin_time, fe, dev)]
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("degrees", [True, False])
def test_mot_and_csv_readers_give_identical_results(tmp_path, novice, degrees):
    mot = tmp_path / "stroke.mot"
    write_mot(mot, novice, degrees=degrees)
    emg = tmp_path / "emg.csv"
    emg.write_text(
        "time_s,emg\n"
        + "\n".join(f"{t:.6f},{e:.6f}" for t, e in zip(novice.emg_time, novice.emg["ecrb"]))
    )
    from_mot = bh.load_stroke(
        mot, emg=emg, flexion_column="wrist_flex", deviation_column="wrist_dev"
    )
    from_mot = bh.Stroke(**{**from_mot.__dict__, "impact": novice.impact})
    a = bh.replay(novice, [bh.Variant.DYNAMIC])[bh.Variant.DYNAMIC]
    b = bh.replay(from_mot, [bh.Variant.DYNAMIC])[bh.Variant.DYNAMIC]
    assert_allclose(b.force, a.force, rtol=1e-6, atol=1e-6)
    assert_allclose(b.mtu_length, a.mtu_length, rtol=0, atol=1e-9)


def test_backhand_command(tmp_path):
    out = tmp_path / "bh"
    proc = run_cli("backhand", "--group", "advanced", "--all-variants", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())["muscles"]["ecrb"]
    assert summary["driven"] is True
    for variant in ("dynamic", "isometric", "flexion-extension", "deviation"):
        for key in (
            "peak_force_N",
            "peak_force_time_s",
            "peak_force_time_rel_impact_s",
            "max_tendon_stress_MPa",
            "mtu_length_change_at_impact_mm",
            "min_length_change_from_rest_mm",
            "max_length_change_from_rest_mm",
        ):
            assert isinstance(summary[variant][key], float), (variant, key)
    assert_allclose(summary["dynamic"]["peak_force_N"], 89.9, rtol=1e-3)
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in (
        "time_s",
        "ecrb_stimulation",
        "dynamic_ecrb_force_N",
        "isometric_ecrb_mtu_length_m",
        "dynamic_ecrb_cc_length_m",
        "dynamic_ecrb_secf_stretch_m",
        "dynamic_ecrb_tendon_length_m",
        "dynamic_ecrb_fiber_length_m",
    ):
        assert col in header
    verify = subprocess.run(
        [rerun_cli(), "rrd", "verify", str(out / "run.rrd")], capture_output=True, text=True
    )
    assert verify.returncode == 0, verify.stderr
    for fig in (
        "fig4_1_inputs",
        "fig4_2_force",
        "fig4_3_length_change",
        "fig4_4_variants",
        "fig4_6_elements",
    ):
        assert (out / f"{fig}.png").exists()


def test_one_variant(tmp_path):
    proc = run_cli(
        "backhand", "--group", "novice", "--variant", "isometric", "--out", str(tmp_path)
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())["muscles"]["ecrb"]
    assert set(summary) >= {"isometric"}
    assert "dynamic" not in summary


GOOD = "time_s,emg,flexion_deg,deviation_deg\n0,0.1,0,0\n0.007,0.1,1,1\n0.014,0.1,2,2\n"


@pytest.mark.parametrize(
    "content, message",
    [
        (
            "time_s,emg,flexion_deg\n0,0.1,0\n",
            r"line 1: required column 'deviation_deg' is missing",
        ),
        (
            GOOD.replace("0.007,0.1,1,1", "0.007,0.1,nan,1"),
            r"line 3, column 'flexion_deg': not a finite number: 'nan'",
        ),
        (GOOD.replace("0.014", "0.005"), r"line 4, column 'time_s': time must increase strictly"),
        (
            GOOD.replace("0.007,0.1,1,1", "0.007,0.1,80,1"),
            r"line 3, column 'flexion_deg': 80.0 deg is outside the model's range -70..70 deg",
        ),
        (
            GOOD.replace("0.007,0.1,1,1", "0.007,1.2,1,1"),
            r"line 3, column 'emg': emg must be within \[0, 1\], got 1.2",
        ),
    ],
)
def test_bad_stroke_files(tmp_path, content, message):
    import re

    path = tmp_path / "stroke.csv"
    path.write_text(content)
    proc = run_cli("backhand", "--input", str(path), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    assert re.search(rf"stroke.csv, {message}", proc.stderr), proc.stderr
    assert not (tmp_path / "o" / "summary.json").exists()


def test_bad_motion_file(tmp_path, novice):
    mot = tmp_path / "s.mot"
    mot.write_text("stroke\nendheader\ntime\tflexion\tdeviation\n0\t0\t0\n")
    proc = run_cli("backhand", "--input", str(mot), "--emg", str(mot), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "header lacks inDegrees=yes|no" in proc.stderr
    proc = run_cli("backhand", "--input", str(mot), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "needs the EMG in a second file" in proc.stderr
