"""Figures read right: axes, units, legends and titles checked on the matplotlib objects."""

import subprocess
import sys
import tempfile

import numpy as np
import pytest

from forearm_sim.experiments import mujoco_runs as X
from forearm_sim.experiments import muscle as mx
from forearm_sim.muscle.parameters import fpl
from forearm_sim.muscle.scaling import ecrb
from forearm_sim.reporting import figures


@pytest.fixture
def captured(monkeypatch, tmp_path):
    """Figures drawn by the figure functions, kept open instead of saved."""
    figs = []

    def keep(fig, path):
        fig.tight_layout()
        figs.append(fig)

    monkeypatch.setattr(figures, "_save", keep)
    yield figs
    for fig in figs:  # the tests have read them; close them as _save would have
        figures.plt.close(fig)


@pytest.fixture(scope="module")
def curves():
    return mx.element_curves(fpl(), ecrb())


def legend_texts(ax):
    legend = ax.get_legend()
    return [t.get_text() for t in legend.get_texts()] if legend else []


def test_force_velocity_spans_the_physiological_range(captured, curves, tmp_path):
    figures.force_velocity(curves, tmp_path / "fv.png")
    ax = captured[0].axes[0]
    lo, hi = ax.get_xlim()
    vmax = fpl().max_shortening_velocity
    assert -0.6 * vmax < lo < 0 < 0.9 * vmax < hi < 1.2 * vmax  # eccentric side visible
    assert "m/s" in ax.get_xlabel() and "(N)" in ax.get_ylabel()
    assert "unloaded speed b·act·Po/a" in legend_texts(ax)
    assert {"activation 0.18", "activation 0.54", "activation 0.90"} <= set(legend_texts(ax))


def test_ecrb_fpl_force_velocity_marks_both_vmax(captured, curves, tmp_path):
    figures.fv_ecrb_fpl(curves, tmp_path / "fv.png")
    ax = captured[0].axes[0]
    assert ax.get_xlim()[1] < 1.3 * ecrb().max_shortening_velocity
    texts = legend_texts(ax)
    assert any("Vmax 0.346" in t for t in texts) and any("Vmax 1.006" in t for t in texts)


def test_contraction_right_axis_has_a_unit_and_every_line_is_in_the_legend(captured, tmp_path):
    t, u = np.arange(0, 0.5, 1e-3), np.full(500, 0.3)
    r = X.isometric(t, u)
    figures.contraction(r.columns, "fpl", "isometric", tmp_path / "c.png")
    ax, ax2 = captured[0].axes
    assert ax2.get_ylabel() == "Stimulation, activation (0-1)"
    assert legend_texts(ax) == ["force", "stimulation (delayed)", "activation"]


def test_stimulation_torques_legend_includes_the_train(captured, tmp_path):
    r = X.stimulate()
    figures.stimulation_torques(r, tmp_path / "s.png")
    ax, ax2 = captured[0].axes
    assert "processed train" in legend_texts(ax)
    assert ax2.get_ylabel() == "Stimulation (0-1)"


def test_stretch_titles_name_thesis_figures_only_for_ecrb(captured, tmp_path):
    fpl_run = X.stretch(muscle="fpl", amplitude_deg=3, duration_ms=9, torque_nm=0.75)
    figures.quick_stretch([fpl_run], tmp_path / "a.png")
    assert "Fig." not in captured[-1].axes[0].get_title()
    ecrb_run = X.stretch(muscle="ecrb", amplitude_deg=3, duration_ms=100, torque_nm=0.3)
    figures.quick_stretch([ecrb_run], tmp_path / "b.png")
    # One hold: the title says it (the legend then names each stretch only).
    assert captured[-1].axes[0].get_title() == "Fig. 3.16 ECRB quick stretches from a 0.3 N m hold"
    assert legend_texts(captured[-1].axes[0]) == ["ECRB 3° in 100 ms"]


def test_torque_angle_uses_one_angle_unit(captured, tmp_path):
    figures.torque_angle(mx.mvc_torque_angle(), tmp_path / "ta.png")
    ax = captured[0].axes[0]
    assert "(deg)" in ax.get_xlabel()
    assert legend_texts(ax)[1] == "rest angle 29.8° (0.52 rad)"
    assert ax.get_lines()[1].get_xdata()[0] == pytest.approx(np.degrees(0.52))


def test_inertia_acceleration_axis_is_scaled_to_the_contraction(captured, tmp_path):
    results = [X.inertia(load) for load in X.LOAD_NAMES]
    figures.inertia_kinematics(results, tmp_path / "i.png")
    acc = captured[0].axes[2]
    lo, hi = acc.get_ylim()
    free = max(
        float(np.max(r.columns["ip_acceleration_rad_s2"][r.columns["ip_angle_rad"] < 1.6]))
        for r in results
    )
    assert hi < 1.5 * free and lo > -0.5 * free  # the stop's spikes do not set the scale
    assert any("joint stop" in t.get_text() for t in acc.texts)
    assert "rad/s²" in acc.get_ylabel()


def test_user_stroke_figures_carry_no_thesis_figure_number(tmp_path):
    from forearm_sim.reporting import report

    stroke = tmp_path / "mine.csv"
    t = np.arange(0, 1.5, 1 / 143)
    rows = [f"{a:.5f},{0.3:.3f},{-20 + 10 * np.sin(a):.3f},{5.0:.3f}" for a in t]
    stroke.write_text("# impact_s: 1.0\ntime_s,emg,flexion_deg,deviation_deg\n" + "\n".join(rows))
    titles = []

    def keep(fig, path):
        titles.append(fig.axes[0].get_title())
        figures.plt.close(fig)  # _save closes what it saves; so must its stand-in

    mp = pytest.MonkeyPatch()
    mp.setattr(figures, "_save", keep)
    try:
        report.backhand(tmp_path / "out", input=str(stroke), record=False)
        report.backhand(tmp_path / "nov", group="novice", record=False)
    finally:
        mp.undo()
    mine, novice = titles[:6], titles[6:]  # six backhand figures per replay
    assert all("Fig." not in x and "reconstructed" not in x for x in mine), mine
    assert all("mine.csv" in x for x in mine[:3])
    assert novice[0] == "Fig. 4.1 backhand inputs (novice, reconstructed)"


def test_rise_times_of_a_plateau():
    t = np.linspace(0, 2, 2001)
    f = np.clip(t / 1.0, 0, 1) * 100 + 1e-9 * t  # ramp to a plateau still creeping up
    r = mx.rise_times(t, f)
    assert r["time_to_peak_s"] == pytest.approx(2.0)  # the misleading one
    assert r["time_to_99pct_peak_s"] == pytest.approx(0.99, abs=1e-6)  # interpolated
    assert r["rise_time_10_90_s"] == pytest.approx(0.8, abs=1e-6)


def test_rise_times_count_from_a_steady_start():
    # A run that starts in a steady state at 40 N and rises to 100 N: levels are of the
    # rise, so 10 % is 46 N, not 10 N (which the first sample already exceeds).
    t = np.linspace(0, 1, 1001)
    f = 40 + 60 * np.clip((t - 0.2) / 0.5, 0, 1)
    r = mx.rise_times(t, f)
    assert r["rise_time_10_90_s"] == pytest.approx(0.4, abs=1e-6)
    assert r["time_to_99pct_peak_s"] == pytest.approx(0.695, abs=1e-6)


def test_every_recording_has_its_own_id_and_panels_do_not_mix_units(tmp_path):
    from forearm_sim import models
    from forearm_sim.io import recording

    a = recording.RunRecorder(tmp_path / "a.rrd", models.load_thumb())
    b = recording.RunRecorder(tmp_path / "b.rrd", models.load_thumb())
    assert a.recording_id != b.recording_id
    assert a.recording_id.startswith("forearm_sim-thumb_ip-")
    units = {
        "muscles/ecrb/dynamic/force_N": "N",
        "muscles/ecrb/dynamic/mtu_length_m": "m",
        "joints/ip/angle_rad": "rad",
        "joints/ip/velocity_rad_s": "rad/s",
        "joints/ip/acceleration_rad_s2": "rad/s²",
        "series/ip_motor_torque_Nm": "N m",
        "muscles/fpl/tendon_stress_Pa": "Pa",
        "muscles/fpl/activation": "1",
        "muscles/fpl/cc_velocity_m_per_s": "m/s",
    }
    assert {k: recording.unit_of(k) for k in units} == units


def test_version_and_python_dash_m():
    from forearm_sim import __version__

    for cmd in ([sys.executable, "-m", "forearm_sim", "--version"],):
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tempfile.gettempdir())
        assert proc.returncode == 0
        assert proc.stdout.strip() == f"forearm-sim {__version__}"


def test_bench_prints_a_table(monkeypatch, capsys):
    from forearm_sim import bench
    from forearm_sim.cli import main

    monkeypatch.setattr(
        bench, "run", lambda: {"muscle_step_us": 1.0123, "machine": {"python": "3.11"}}
    )
    assert main(["bench"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["figure", "value"]
    assert out[1].split() == ["muscle_step_us", "1.012"]
    assert out[2] == "machine: python 3.11"
