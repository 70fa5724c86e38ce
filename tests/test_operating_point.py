"""The thesis's operating point: F-L on the kinematic length axis, the stated facts at
once through the public commands, and runs that start in equilibrium."""

import json
import math
import re

import numpy as np
import pytest
from conftest import run_cli
from numpy.testing import assert_allclose

from forearm_sim import thesis
from forearm_sim.cli import main
from forearm_sim.experiments import backhand as bh
from forearm_sim.experiments import mujoco_runs as X
from forearm_sim.experiments import muscle as mx
from forearm_sim.muscle.musculotendon import Musculotendon
from forearm_sim.muscle.parameters import ForceLengthAxis, fpl
from forearm_sim.muscle.scaling import ecrb


@pytest.mark.parametrize(("torque", "activation"), [(0.25, 0.18), (0.75, 0.54), (1.25, 0.90)])
def test_stretch_command_reports_the_stated_hold_activation(tmp_path, torque, activation):
    # Done-when of the operating-point issue, through the installed command.
    out = tmp_path / "st"
    proc = run_cli(
        "stretch", "--muscle", "fpl", "--amplitude-deg", "3", "--duration-ms", "9",
        "--torque-Nm", str(torque), "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert abs(summary["activation"] - activation) <= 0.005
    assert_allclose(summary["initial_force_N"], torque / thesis.FPL_IP_MOMENT_ARM, rtol=1e-6)


def test_info_says_which_force_length_axis_is_in_force(capsys):
    assert main(["info", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)["muscles"]
    for name in ("fpl", "ecrb"):
        assert data[name]["force_length_axis"]["value"] == "kinematic"
        assert data[name]["fl_reference_length"]["value"] == pytest.approx(1.01)
    assert data["fpl"]["force_length_axis"]["provenance"] == "stated"
    assert data["fpl"]["fl_reference_length"]["provenance"] == "stated"
    # ECRB's reference posture (the neutral wrist) is a reconstruction by analogy.
    assert data["ecrb"]["force_length_axis"]["provenance"] == "derived"
    assert data["ecrb"]["fl_reference_length"]["provenance"] == "reconstructed"
    assert "analogy" in data["ecrb"]["fl_reference_length"]["source"]
    assert main(["info", "--muscle", "fpl"]) == 0
    assert re.search(r"force_length_axis\s+kinematic", capsys.readouterr().out)


def test_ecrb_inherits_the_axis_and_curve_of_its_reference():
    for axis in ForceLengthAxis:
        ref = fpl(force_length_axis=axis)
        e = ecrb(ref)
        assert e.force_length_axis is axis
        assert (e.fl_width_short, e.fl_width_long) == (ref.fl_width_short, ref.fl_width_long)


# --- Equilibrium starts ----------------------------------------------------------------


def steady_force(muscle, mtu_length, u0):
    """Force of the isometric steady state of a constant stimulation u0 (activation u0)."""
    return muscle.steady_force(mtu_length, u0)


def test_muscle_simulation_starts_in_the_steady_state_of_its_first_sample():
    m = Musculotendon(fpl())
    L = m.reference_mtu_length()
    t = np.arange(0.0, 0.3, 5e-4)
    u = np.full_like(t, 0.3)
    tr = m.simulate(t, u, L)
    assert_allclose(tr.force[0], steady_force(m, L, 0.3), rtol=1e-9)
    assert_allclose(tr.force, tr.force[0], rtol=1e-8)  # nothing to settle
    relaxed = m.simulate(t, u, L, relaxed_start=True)
    assert relaxed.activation[0] == 0.0 and relaxed.force[0] == 0.0


@pytest.mark.parametrize("muscle", ["fpl", "ecrb"])
def test_mujoco_isometric_first_row_is_in_equilibrium(muscle):
    t = np.arange(0.0, 0.4, 1e-3)
    u = 0.25 + 0.5 * (t > 0.2)
    r = X.isometric(t, u, muscle=muscle)
    cols = r.columns
    h = Musculotendon(fpl() if muscle == "fpl" else ecrb())
    f0 = steady_force(h, float(cols[f"{muscle}_mtu_length_m"][0]), 0.25)
    assert_allclose(cols[f"{muscle}_force_N"][0], f0, rtol=0.01)
    # Before the step reaches the muscle (0.2 s + 50 ms delay) the force does not move.
    early = cols["time_s"] < 0.24
    assert_allclose(cols[f"{muscle}_force_N"][early], f0, rtol=0.01)
    relaxed = X.isometric(t, u, muscle=muscle, relaxed_start=True).columns
    assert relaxed[f"{muscle}_force_N"][0] == 0.0


def test_inertia_with_a_user_stimulation_starts_in_its_steady_state():
    t = np.arange(0.0, 0.3, 5e-4)
    u = np.full_like(t, 0.2)
    r = X.inertia("medium", time=t, stimulation=u, duration=0.05)
    m = Musculotendon(fpl(), "methods")
    L0 = float(r.columns["fpl_mtu_length_m"][0])
    assert_allclose(r.columns["fpl_force_N"][0], steady_force(m, L0, 0.2), rtol=0.01)
    assert r.columns["ip_angle_rad"][0] == X.INERTIA_START_ANGLE


def test_muscle_only_isometric_starts_in_equilibrium():
    t = np.arange(0.0, 0.5, 1e-3)
    r = mx.isometric_contraction(t, np.full_like(t, 0.4))
    tr = r.trajectory
    assert_allclose(tr.force[0], steady_force(r.muscle, tr.mtu_length[0], 0.4), rtol=1e-9)


@pytest.mark.parametrize("group", bh.GROUPS)
def test_backhand_replays_start_in_the_steady_state_of_the_first_emg_sample(group):
    stroke = bh.builtin_stroke(group)
    replays = bh.replay(stroke)
    m = Musculotendon(ecrb(), "methods")
    for r in replays.values():
        f0 = steady_force(m, float(r.mtu_length[0]), float(r.stimulation[0]))
        assert f0 > 1.0  # the shipped EMG has a 0.1 x amplitude baseline
        assert_allclose(r.force[0], f0, rtol=0.01)
    iso = replays[bh.Variant.ISOMETRIC]
    # Held length, constant EMG until the delay has passed the first change: no transient.
    quiet = iso.time < iso.time[0] + 0.05
    assert_allclose(iso.force[quiet], iso.force[0], rtol=1e-3)


def test_replay_relaxed_start_on_request():
    r = bh.replay(bh.builtin_stroke("novice"), [bh.Variant.DYNAMIC], relaxed_start=True)
    assert r[bh.Variant.DYNAMIC].force[0] == 0.0


def test_reference_posture_is_where_the_kinematic_length_is_1_01_lo():
    # FPL's reference posture is 0.52 rad; the MVC torque peaks where L_k = Lo (0.551 rad).
    m = Musculotendon(fpl())
    peak = 0.52 + 0.01 * m.params.optimal_fiber_length / thesis.FPL_IP_MOMENT_ARM
    assert_allclose(peak, 0.5514, atol=1e-4)
    ta = mx.mvc_torque_angle(m, np.array([0.52, peak, math.radians(60)]))
    assert ta.torque[1] > ta.torque[0] > ta.torque[2]
    assert_allclose(ta.force[1], m.params.max_isometric_force, rtol=1e-6)


# --- The cc axis through MuJoCo, and the stiffness table ---------------------------------


def test_cc_axis_through_the_mujoco_coupling_holds_act_fl_po():
    import mujoco

    from forearm_sim import models as mjcf
    from forearm_sim.coupling import callbacks

    model = mjcf.load_thumb(load="none")
    muscle = Musculotendon(fpl(force_length_axis=ForceLengthAxis.CC), "isometric")
    (h,) = callbacks.attach(model, {"fpl": muscle}, reference_qpos={"ip": 0.52})
    try:
        data = mujoco.MjData(model)
        data.qpos[0] = 0.52
        callbacks.initialize(model, data, activation=0.6)
        mjcf.set_lock(model, data, "ip_lock", active=True, angle=0.52)
        for _ in range(400):
            data.ctrl[h.stimulation_id] = 0.6
            mujoco.mj_step(model, data)
        mujoco.mj_forward(model, data)
        s = h.state(data)
        fl = muscle.force_length_factor(s.cc_length, h.mtu_length(data))
        # On the cc axis F-L is read at the CC length: here, away from 1.
        assert fl == pytest.approx(
            float(
                np.exp(
                    -(
                        (
                            ((s.cc_length / muscle.params.optimal_fiber_length) - 1)
                            / muscle.params.fl_width_long
                        )
                        ** 2
                    )
                )
            ),
            rel=1e-12,
        )
        # Started in equilibrium, held by the (slightly compliant) lock: within 1e-4.
        assert_allclose(h.force(data), 0.6 * fl * muscle.params.max_isometric_force, rtol=1e-4)
    finally:
        callbacks.detach(model)


def test_stiffness_rows_put_fig_2_6_and_the_law_beside_the_recovered_kf():
    from forearm_sim.experiments import stiffness

    rows, _ = stiffness.protocol(rotations=stiffness.ROTATIONS[:1])
    assert len(rows) == 6  # 3 holds x stretch and release
    for r in rows:
        slope, intercept = thesis.FIG2_6_SECF_LINES[r["amplitude_deg"]]
        assert_allclose(
            r["thesis_fig2_6_secf_stiffness_N_per_mm"], slope * r["initial_force_N"] + intercept
        )
        # The CC yields, so a recovered kf never exceeds the SECf law it is built on, and
        # it falls the later it is read.
        assert (
            r["recovered_secf_stiffness_late_N_per_mm"]
            < r["recovered_secf_stiffness_N_per_mm"]
            < r["recovered_secf_stiffness_ramp_end_N_per_mm"]
            < r["secf_stiffness_N_per_mm"]
        )
        assert (r["static_window_start_ms"], r["static_window_end_ms"]) == (1.0, 3.0)
        assert set(stiffness.COLUMNS) <= set(r)


def test_ecrb_provenance_is_not_circular():
    # Po is the stated source; PCSA is derived from it (not the other way round too).
    notes = ecrb().info()
    assert notes["max_isometric_force"]["provenance"] == "stated"
    assert "199.4" in notes["max_isometric_force"]["source"]
    assert notes["pcsa"]["provenance"] == "derived"
    assert "Po" in notes["pcsa"]["source"]
