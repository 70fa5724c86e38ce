"""The wrist prime movers (issue 13): scaled by the thesis's rule from one source, and the
strength map's bookkeeping."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from forearm_sim.experiments import strength
from forearm_sim.muscle import prime_movers as pm
from forearm_sim.muscle import reconstruction
from forearm_sim.muscle.musculotendon import Musculotendon
from forearm_sim.muscle.parameters import Provenance, fpl
from forearm_sim.muscle.scaling import ecrb

ALL = ("ecrb", *pm.NAMES)


def _params(name):
    return ecrb() if name == "ecrb" else pm.prime_mover(name)


@pytest.mark.parametrize("name", pm.NAMES)
def test_scaling_rule_holds(name):
    """Po = specific tension x PCSA; a/Po, b/Lo and Ps/Po as FPL's; SECf stiffness by the
    PCSA ratio / fibre-length ratio (ch.3 §2.4); relative to ECRB, the source's ratios."""
    p, ref, e, row, anchor = (
        pm.prime_mover(name),
        fpl(),
        ecrb(),
        pm.source_table()[name],
        pm.source_table()["ecrb"],
    )
    assert p.max_isometric_force == pytest.approx(ref.specific_tension * p.pcsa, rel=1e-12)
    assert p.hill_a / p.max_isometric_force == pytest.approx(ref.hill_a / ref.max_isometric_force)
    assert p.hill_b / p.optimal_fiber_length == pytest.approx(ref.hill_b / ref.optimal_fiber_length)
    k = (p.pcsa / ref.pcsa) / (p.optimal_fiber_length / ref.optimal_fiber_length)
    assert p.secf_stiffness_passive == pytest.approx(ref.secf_stiffness_passive * k)
    assert p.secf_stiffness_gain == pytest.approx(ref.secf_stiffness_gain * k)
    assert p.max_isometric_force / e.max_isometric_force == pytest.approx(
        row.max_isometric_force / anchor.max_isometric_force, rel=1e-12
    )
    assert p.optimal_fiber_length / e.optimal_fiber_length == pytest.approx(
        row.optimal_fiber_length / anchor.optimal_fiber_length, rel=1e-12
    )
    # Same tendon stress at Po as ECRB's tendon (the documented analogy).
    assert p.max_isometric_force / p.tendon_csa == pytest.approx(
        e.max_isometric_force / e.tendon_csa, rel=1e-12
    )


@pytest.mark.parametrize("name", pm.NAMES)
def test_anchored_at_the_neutral_wrist(name):
    """The anchoring: the neutral wrist's musculotendon length is 0.296 m x the source's
    length ratio to ECRB, and equals Lo + Po/k_f(1) + tendon length under Po; there the
    kinematic F-L argument is 1.01 (the resting length), so MVC force = FL(1.01) Po and
    the CC is within 0.05 % of Lo (it carries 0.9985 Po, not Po)."""
    p = pm.prime_mover(name)
    m = Musculotendon(p)
    row, anchor = pm.source_table()[name], pm.source_table()["ecrb"]
    neutral = reconstruction.ECRB_NEUTRAL_MTU_LENGTH * row.mtu_length / anchor.mtu_length
    assert m.reference_mtu_length() == pytest.approx(neutral, rel=1e-12)
    force = m.steady_force(neutral, 1.0)
    fl_rest = math.exp(-(((1.01 - 1.0) / p.fl_width_long) ** 2))
    assert force == pytest.approx(fl_rest * p.max_isometric_force, rel=1e-6)
    assert m.equilibrium(neutral, 1.0).cc_length == pytest.approx(p.optimal_fiber_length, rel=5e-4)


@pytest.mark.parametrize("name", pm.NAMES)
def test_every_value_has_provenance_naming_the_source(name):
    p = pm.prime_mover(name)
    assert "Gonzalez" in p.notes["pcsa"].source
    assert "Gonzalez" in p.notes["optimal_fiber_length"].source
    assert p.notes["tendon_csa"].provenance is Provenance.RECONSTRUCTED


def test_moment_arm_signs_say_what_each_muscle_does():
    """Anatomy: FCR and FCU flex, ECRB, ECRL and ECU extend; ECRB, ECRL and FCR deviate
    radially, ECU and FCU ulnarly (a muscle shortens when the joint moves its way)."""
    arms = {m: pm.moment_arms(m) for m in ALL}
    assert {m for m, (f, _) in arms.items() if f < 0} == {"fcr", "fcu"}
    assert {m for m, (_, d) in arms.items() if d < 0} == {"ecu", "fcu"}
    # ECRB keeps the thesis's 15.0 / 11.7 mm, not the source's 16.3 / 13.9 mm.
    assert arms["ecrb"] == (pytest.approx(15.0e-3), pytest.approx(11.7e-3))
    src = pm.source_table()["ecrb"]
    assert (src.dl_dflexion, src.dl_ddeviation) == (
        pytest.approx(16.3e-3, abs=5e-5),
        pytest.approx(13.9e-3, abs=5e-5),
    )


def test_unknown_prime_mover_is_refused_naming_the_choices():
    with pytest.raises(ValueError, match="ecrl, ecu, fcr, fcu"):
        pm.prime_mover("ecrx")


def _map(flexion, deviation):
    muscles = [
        strength.StrengthMuscle(n, Musculotendon(_params(n)), pm.moment_arms(n)) for n in ALL
    ]
    return muscles, strength.strength_map(muscles, flexion, deviation)


def test_strength_map_groups_and_torque_bookkeeping():
    flexion = np.radians(np.arange(-70, 71, 10))
    deviation = np.radians(np.arange(-25, 36, 10))
    muscles, smap = _map(flexion, deviation)
    assert smap.members == {
        "flexors": ("fcr", "fcu"),
        "extensors": ("ecrb", "ecrl", "ecu"),
        "ulnar_deviators": ("ecu", "fcu"),
        "radial_deviators": ("ecrb", "ecrl", "fcr"),
    }
    for m in muscles:  # torque = -F dL/dq, about both axes, everywhere
        np.testing.assert_allclose(smap.torque[m.name][0], -smap.force[m.name] * m.dl_dq[0])
        np.testing.assert_allclose(smap.torque[m.name][1], -smap.force[m.name] * m.dl_dq[1])
    np.testing.assert_allclose(
        smap.group_torque["extensors"],
        sum(smap.torque[n][0] for n in ("ecrb", "ecrl", "ecu")),
    )
    assert np.all(smap.group_torque["flexors"] > 0) and np.all(smap.group_torque["extensors"] < 0)
    cols = smap.columns
    assert len(cols["flexion_rad"]) == flexion.size * deviation.size
    assert set(map(len, cols.values())) == {flexion.size * deviation.size}


def test_mvc_force_peaks_where_the_muscle_is_at_lo():
    """On the kinematic F-L axis the MVC force peaks where L_k = Lo, i.e. 0.01 Lo shorter
    than at neutral: at flexion q* = -0.01 Lo / (dL/dflexion) (deviation 0); and it is
    below Po everywhere."""
    flexion = np.radians(np.arange(-70, 70.01, 0.1))
    _, smap = _map(flexion, np.array([0.0]))
    for n in ALL:
        p = _params(n)
        f = smap.force[n][:, 0]
        assert f.max() <= p.max_isometric_force * (1 + 1e-9)
        q_star = -0.01 * p.optimal_fiber_length / pm.moment_arms(n)[0]
        assert flexion[int(np.argmax(f))] == pytest.approx(q_star, abs=math.radians(0.1))


@settings(max_examples=25, deadline=None)
@given(
    flexion=st.floats(math.radians(-70), math.radians(70)),
    deviation=st.floats(math.radians(-25), math.radians(35)),
)
def test_map_torques_are_the_models_generalized_forces_at_any_posture(flexion, deviation):
    """Independent of the map's formula: at a random posture, each muscle's map torque is
    -F times dL/dq from central differences of MuJoCo's tendon length there (the model's
    geometry, not the map's moment arms), to 1e-6 relative; F is in [0, Po]."""
    import mujoco

    from forearm_sim import models

    muscles, smap = _map(np.array([flexion]), np.array([deviation]))
    model = models.load_wrist()
    data = mujoco.MjData(model)
    q = {"flexion": flexion, "deviation": deviation}
    h = 1e-6

    def lengths(joint, dq):
        for j, v in q.items():
            data.qpos[model.joint(j).qposadr[0]] = v + (dq if j == joint else 0.0)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_tendon(model, data)
        return {m.name: data.ten_length[model.tendon(m.name).id] for m in muscles}

    for axis, joint in enumerate(("flexion", "deviation")):
        plus, minus = lengths(joint, h), lengths(joint, -h)
        for m in muscles:
            force = smap.force[m.name][0, 0]
            assert 0.0 <= force <= _params(m.name).max_isometric_force
            dl_dq = (plus[m.name] - minus[m.name]) / (2 * h)
            assert smap.torque[m.name][axis][0, 0] == pytest.approx(-force * dl_dq, rel=1e-6)


def test_the_wrist_model_carries_every_prime_mover_with_the_sources_moment_arms():
    """Signs from the generated paths (tendon Jacobian), equal to the source's dL/dq at
    neutral (ECRB: the thesis's), to 1e-9 relative over the whole range (capstans)."""
    import mujoco

    from forearm_sim import models

    model = models.load_wrist()
    data = mujoco.MjData(model)
    flexion = model.joint("flexion").qposadr[0]
    deviation = model.joint("deviation").qposadr[0]
    for f in np.radians((-70.0, 0.0, 70.0)):
        for d in np.radians((-30.0, 0.0, 45.0)):
            data.qpos[flexion], data.qpos[deviation] = f, d
            mujoco.mj_forward(model, data)
            for name in ALL:
                arms = models.moment_arms(model, data, name)
                want = pm.moment_arms(name)
                assert (arms["flexion"], arms["deviation"]) == (
                    pytest.approx(want[0], rel=1e-9),
                    pytest.approx(want[1], rel=1e-9),
                ), name


def test_backhand_replay_reports_every_muscles_length_change_and_drives_only_ecrb():
    """The shipped strokes have ECRB's EMG only: the other prime movers are replayed for
    their lengths (kinematics alone, r theta on capstans) and reported as not driven."""
    from forearm_sim.experiments import backhand as bh

    stroke = bh.builtin_stroke("advanced")
    replays = bh.replay_all(stroke, [bh.Variant.DYNAMIC])
    cols = bh.columns(replays)
    summary = bh.summary(replays, stroke)["muscles"]
    for name in pm.NAMES:
        r = replays[name][bh.Variant.DYNAMIC]
        assert not r.driven and r.force is None
        assert f"dynamic_{name}_force_N" not in cols
        assert summary[name]["driven"] is False
        arm_fe, arm_dev = pm.moment_arms(name)
        expected = arm_fe * r.flexion + arm_dev * r.deviation
        np.testing.assert_allclose(r.length_change_from_rest, expected, rtol=0, atol=1e-5)
        np.testing.assert_allclose(
            cols[f"dynamic_{name}_length_change_from_rest_m"], r.length_change_from_rest
        )
    assert replays["ecrb"][bh.Variant.DYNAMIC].driven


def test_strength_command_writes_the_map_and_refuses_a_bad_step(tmp_path, capsys):
    import json

    from conftest import cli_in_process

    from forearm_sim.io import tables

    out = tmp_path / "s"
    rc, err = cli_in_process(capsys, "strength", "--out", out, "--step-deg", "10")
    assert rc == 0, err
    summary = json.loads((out / "summary.json").read_text())
    names = [f"{m}_torque_flexion_Nm" for m in ALL]
    table = tables.read_table(
        out / "strength.csv",
        required=(
            "flexion_rad",
            "deviation_rad",
            "flexors_torque_Nm",
            "extensors_torque_Nm",
            *names,
        ),
    )
    c = table.columns
    assert len(c["flexion_rad"]) == 15 * 6  # -70..70 by 10 deg x -20..30 by 10 deg
    np.testing.assert_allclose(
        c["flexors_torque_Nm"], c["fcr_torque_flexion_Nm"] + c["fcu_torque_flexion_Nm"], rtol=1e-9
    )
    peak = np.max(np.abs(c["extensors_torque_Nm"]))
    assert summary["groups"]["extensors"]["peak_torque_Nm"] == pytest.approx(peak, rel=1e-9)
    assert summary["published"]["flexors"]["mean_Nm"] == 12.2
    for f in ("strength_map.png", "moment_arms.png", "manifest.json"):
        assert (out / f).is_file()
    bad = tmp_path / "bad"
    rc, err = cli_in_process(capsys, "strength", "--out", bad, "--step-deg", "0.1")
    assert rc == 2 and "--step-deg must be in [0.5, 35] deg" in err
    assert not bad.exists()


def _stroke_file(path, extra: dict, *, drop_unnamed=False):
    """The shipped advanced stroke with extra EMG columns (name -> function of ECRB's)."""
    from importlib import resources

    lines = (resources.files("forearm_sim.data") / "backhand_advanced.csv").read_text().splitlines()
    i = next(k for k, line in enumerate(lines) if not line.startswith("#"))
    header = lines[i].split(",")
    e = header.index("emg")
    keep = [k for k in range(len(header)) if not (drop_unnamed and k == e)]
    out = lines[:i] + [",".join([header[k] for k in keep] + list(extra))]
    for line in lines[i + 1 :]:
        cells = line.split(",")
        out.append(",".join([cells[k] for k in keep] + [f(cells[e]) for f in extra.values()]))
    path.write_text("\n".join(out) + "\n")
    return path


def test_a_stroke_drives_every_muscle_it_has_an_emg_column_for(tmp_path):
    from forearm_sim.experiments import backhand as bh

    both = bh.load_stroke(
        _stroke_file(tmp_path / "a.csv", {"emg_fcr": lambda u: f"{float(u) / 2}"})
    )
    assert set(both.emg) == {"ecrb", "fcr"}
    np.testing.assert_allclose(both.emg["fcr"], both.emg["ecrb"] / 2, rtol=1e-12)
    replays = bh.replay_all(both, [bh.Variant.DYNAMIC])
    assert [m for m, r in replays.items() if r[bh.Variant.DYNAMIC].driven] == ["ecrb", "fcr"]
    shipped = bh.replay_all(bh.builtin_stroke("advanced"), [bh.Variant.DYNAMIC])
    np.testing.assert_array_equal(  # ECRB's force does not depend on FCR being driven
        replays["ecrb"][bh.Variant.DYNAMIC].force, shipped["ecrb"][bh.Variant.DYNAMIC].force
    )
    only = bh.load_stroke(
        _stroke_file(tmp_path / "b.csv", {"emg_ecu": lambda u: u}, drop_unnamed=True)
    )
    assert set(only.emg) == {"ecu"}  # ECRB not driven: no EMG for it


def test_per_muscle_emg_errors_name_file_line_and_column(tmp_path):
    from forearm_sim.errors import InputFileError
    from forearm_sim.experiments import backhand as bh

    twice = _stroke_file(tmp_path / "twice.csv", {"emg_ecrb": lambda u: u})
    with pytest.raises(InputFileError, match="both an unnamed EMG column and 'emg_ecrb'"):
        bh.load_stroke(twice)
    high = _stroke_file(tmp_path / "high.csv", {"emg_fcu": lambda u: f"{float(u) + 1.0}"})
    with pytest.raises(InputFileError, match=r"high\.csv.*line \d+.*emg_fcu.*within \[0, 1\]"):
        bh.load_stroke(high)


def test_moment_arms_by_finite_differences_of_tendon_length_match_the_source():
    """Issue 13's check: at neutral, dL/dq by central differences of MuJoCo's tendon length
    is the source's within 1 mm for each new muscle; ECRB's stays 15.0 / 11.7 mm."""
    import mujoco

    from forearm_sim import models

    model = models.load_wrist()
    data = mujoco.MjData(model)
    h = 1e-6  # rad

    def length(name, joint, dq):
        data.qpos[:] = 0.0
        data.qpos[model.joint(joint).qposadr[0]] = dq
        mujoco.mj_kinematics(model, data)
        mujoco.mj_tendon(model, data)
        return data.ten_length[model.tendon(name).id]

    for name in ALL:
        src = pm.source_table()[name]
        for joint, source in (("flexion", src.dl_dflexion), ("deviation", src.dl_ddeviation)):
            fd = (length(name, joint, h) - length(name, joint, -h)) / (2 * h)
            if name == "ecrb":
                thesis_arm = {"flexion": 15.0e-3, "deviation": 11.7e-3}[joint]
                assert fd == pytest.approx(thesis_arm, abs=1e-6), (name, joint)
            else:
                assert fd == pytest.approx(source, abs=1e-3), (name, joint)
                assert fd == pytest.approx(source, rel=1e-6), (name, joint)  # capstan: exact


@pytest.mark.parametrize("dt", [5e-4, 1e-3, 2e-3])
def test_the_five_muscle_wrist_is_as_stable_as_ecrb_alone(dt):
    """Free wrist, every muscle fully stimulated for 0.5 s (co-contraction, then a slide
    to where the torques balance or to a stop): no MuJoCo warning (step_checked raises on
    one) and a finite state at 0.5, 1 and 2 ms, the steps at which the one-muscle models
    are tested stable (test_coupling)."""
    import mujoco

    from forearm_sim import models
    from forearm_sim.coupling import callbacks
    from forearm_sim.coupling.simulation import step_checked

    model = models.load_wrist()
    model.opt.timestep = dt
    data = mujoco.MjData(model)
    callbacks.initialize(model, data)
    hs = callbacks.muscles_of(model)
    assert [h.name for h in hs] == list(ALL)
    for h in hs:
        data.ctrl[h.stimulation_id] = 1.0
    for _ in range(int(round(0.5 / dt))):
        step_checked(model, data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.act))
    forces = [callbacks.read(h, data).force for h in hs]
    assert all(f > 0.3 * _params(h.name).max_isometric_force for f, h in zip(forces, hs))


def test_per_muscle_activations_and_removals_refuse_what_is_not_there(tmp_path):
    import mujoco

    from forearm_sim import models
    from forearm_sim.coupling import callbacks
    from forearm_sim.errors import InputFileError
    from forearm_sim.experiments import backhand as bh

    model = models.load_wrist()
    assert callbacks.activations(model, {"fcu": 0.3}) == {
        "ecrb": 0.0, "ecrl": 0.0, "ecu": 0.0, "fcr": 0.0, "fcu": 0.3
    }  # fmt: skip
    with pytest.raises(ValueError, match="activation names ecbr, not a muscle of this model"):
        callbacks.activations(model, {"ecbr": 0.13})
    with pytest.raises(ValueError, match=r"activation of fcr must be a finite number in \[0, 1\]"):
        callbacks.activations(model, {"fcr": 1.5})
    spec = mujoco.MjSpec.from_file(str(models.path(models.WRIST)))
    with pytest.raises(ValueError, match="the spec has no muscle 'pl'"):
        callbacks.remove_muscle(spec, "pl")
    callbacks.remove_muscle(spec, "fcu")  # the last: the others keep their ids
    assert [h.name for h in callbacks.muscles_of(spec.compile())] == [
        "ecrb", "ecrl", "ecu", "fcr"
    ]  # fmt: skip
    callbacks.remove_muscle(spec, "ecrl")  # one before others: they must be attached again
    from forearm_sim.errors import MuscleStateError

    with pytest.raises(MuscleStateError, match="does not match its model"):
        callbacks.muscles_of(spec.compile())
    only = _stroke_file(tmp_path / "only.csv", {"emg_ecu": lambda u: u}, drop_unnamed=True)
    with pytest.raises(InputFileError, match="normalise raw EMG.*per-muscle columns"):
        bh.load_stroke(only, emg_max=1e-3)


@pytest.mark.parametrize("name", pm.NAMES)
def test_stimulate_runs_each_prime_mover_with_its_torques_from_its_path(name):
    """Issue 13: `stimulate` for each new muscle (wrist locked at neutral): torques about
    both axes with the signs of its action (extensors extend, ulnar deviators deviate
    ulnarly) and their ratio equal to its moment-arm ratio (all else is relaxed)."""
    from forearm_sim.experiments import mujoco_runs

    s = mujoco_runs.stimulate(muscle=name).summary
    dl_fe, dl_dev = pm.moment_arms(name)
    # extension torque > 0 for an extensor (flexion lengthens it: dL/dflexion > 0)
    assert math.copysign(1.0, s["peak_extension_torque_Nm"]) == math.copysign(1.0, dl_fe)
    assert math.copysign(1.0, s["peak_deviation_torque_Nm"]) == math.copysign(1.0, dl_dev)
    assert s["torque_ratio"] == pytest.approx(dl_fe / dl_dev, rel=5e-3)  # signed
    assert s["peak_force_N"] > 0.9 * pm.prime_mover(name).max_isometric_force
