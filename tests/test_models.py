"""The MJCF models: moment arms, excursion, loads, locks, motors, names, generation."""

import math
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from numpy.testing import assert_allclose

from forearm_sim import models as M
from forearm_sim import registry, thesis
from forearm_sim.geometry import modelgen
from forearm_sim.muscle import reconstruction as rc


def forward(model, **qpos):
    data = mujoco.MjData(model)
    for name, value in qpos.items():
        data.qpos[model.joint(name).qposadr[0]] = value
    mujoco.mj_forward(model, data)
    return data


def test_fpl_moment_arm_is_8_6_mm_over_0_to_90_deg():
    model = M.load_thumb()
    for deg in np.arange(0, 91, 5):
        arm = M.moment_arms(model, forward(model, ip=math.radians(deg)), "fpl")["ip"]
        assert_allclose(-arm, 8.6e-3, rtol=0.01, err_msg=f"{deg} deg")


def test_fpl_moment_arm_by_finite_differences():
    model = M.load_thumb()
    h = 1e-6
    for deg in (0, 45, 90):
        q = math.radians(deg)
        fd = (forward(model, ip=q + h).ten_length[0] - forward(model, ip=q - h).ten_length[0]) / (
            2 * h
        )
        assert_allclose(-fd, 8.6e-3, rtol=0.01)


def test_fpl_excursion_is_r_theta():
    model = M.load_thumb()
    l0 = forward(model, ip=0.0).ten_length[0]
    for deg in (10, 30, 60, 90):
        q = math.radians(deg)
        excursion = l0 - forward(model, ip=q).ten_length[0]
        assert_allclose(excursion, 8.6e-3 * q, rtol=0.01)


def test_ecrb_moment_arms_at_neutral_and_over_backhand_range(capsys):
    model = M.load_wrist()
    arms = M.moment_arms(model, forward(model), "ecrb")
    assert_allclose(arms["flexion"], 15.0e-3, rtol=0.03)  # flexion lengthens ECRB
    assert_allclose(arms["deviation"], 11.7e-3, rtol=0.03)  # ulnar deviation lengthens it
    assert_allclose(arms["flexion"] / arms["deviation"], 1.28, rtol=0.02)
    worst = {"flexion": 0.0, "deviation": 0.0}
    for fe in np.radians(np.arange(-40, 21, 5)):
        for dev in np.radians(np.arange(-15, 31, 5)):
            a = M.moment_arms(model, forward(model, flexion=fe, deviation=dev), "ecrb")
            worst["flexion"] = max(worst["flexion"], abs(a["flexion"] / 15.0e-3 - 1))
            worst["deviation"] = max(worst["deviation"], abs(a["deviation"] / 11.7e-3 - 1))
    print(
        "largest relative moment-arm variation over flexion -40..20 deg, deviation "
        f"-15..30 deg: {worst}"
    )
    assert max(worst.values()) < 0.01


def test_ecrb_excursion_matches_thesis_formula():
    # E = r_ext θ_FE + r_RD θ_RD (ch. 4): flexion and ulnar deviation lengthen ECRB.
    model = M.load_wrist()
    l0 = forward(model).ten_length[0]
    for fe, dev in [(-0.6, 0.4), (0.3, -0.2), (0.1, 0.5)]:
        e = forward(model, flexion=fe, deviation=dev).ten_length[0] - l0
        assert_allclose(
            e, rc.ECRB_EXTENSION_MOMENT_ARM * fe + rc.ECRB_RADIAL_MOMENT_ARM * dev, rtol=0.01
        )


@pytest.mark.parametrize("load", ["none", "small", "medium", "large"])
def test_load_inertia_about_ip_axis(load):
    model = M.load_thumb(load=load)
    inertia = M.mass_matrix(model, forward(model))[0, 0]
    expected = M.LOADS[load] * thesis.LOAD_BAR_RADIUS**2 + thesis.DISTAL_PHALANX_INERTIA
    assert_allclose(inertia, expected, rtol=0.005)
    if load != "none":
        assert_allclose(
            inertia - thesis.DISTAL_PHALANX_INERTIA,
            {"small": 2.45e-4, "medium": 4.9e-4, "large": 9.8e-4}[load],
            rtol=0.005,
        )


def test_unknown_load():
    with pytest.raises(ValueError, match="unknown load 'huge'; choose one of none, small"):
        M.load_thumb(load="huge")


@pytest.mark.parametrize("load", ["none", "large"])
def test_isometric_lock_holds_1_nm(load):
    model = M.load_thumb(load=load)
    data = mujoco.MjData(model)
    data.qpos[0] = thesis.FPL_OPTIMAL_ANGLE
    M.set_lock(model, data, "ip_lock", active=True)
    data.qfrc_applied[0] = 1.0
    for _ in range(2000):
        mujoco.mj_step(model, data)
    assert abs(math.degrees(data.qpos[0] - thesis.FPL_OPTIMAL_ANGLE)) < 0.1
    assert_allclose(data.qfrc_constraint[0], -1.0, rtol=1e-3)  # the torque the lock reads


def test_lock_is_off_by_default():
    model = M.load_thumb()
    data = mujoco.MjData(model)
    data.qfrc_applied[0] = 1e-3
    for _ in range(200):
        mujoco.mj_step(model, data)
    assert data.qpos[0] > 0.01


def test_wrist_locks_read_ecrb_torques_and_transducer_forces():
    model = M.load_wrist()
    data = mujoco.MjData(model)
    M.set_lock(model, data, "flexion_lock", active=True)
    M.set_lock(model, data, "deviation_lock", active=True)
    force = 50.0
    ecrb = model.tendon("ecrb").id
    mujoco.mj_forward(model, data)
    for _ in range(1000):  # a tendon force of 50 N (the muscle itself stays at rest)
        data.qfrc_applied[:] = -force * M.tendon_jacobian(model, data)[ecrb]
        mujoco.mj_step(model, data)
    fe = data.qfrc_constraint[model.joint("flexion").dofadr[0]]
    dev = data.qfrc_constraint[model.joint("deviation").dofadr[0]]
    # The lock holds the muscle's extension (-flexion) and radial (-ulnar) torques.
    assert_allclose([fe, dev], [force * 15.0e-3, force * 11.7e-3], rtol=0.01)
    assert_allclose(fe / dev, 1.28, rtol=0.02)
    hand = model.body("hand").id
    for site, lever in (("extension_transducer", 0.055), ("deviation_transducer", 0.067)):
        pos = model.site(site).pos
        assert model.site_bodyid[model.site(site).id] == hand
        assert_allclose(pos[0], lever, atol=1e-9)


def test_torque_motor_imposes_a_10_deg_rotation_in_30_ms():
    model = M.load_thumb()
    M.enable_motor(model)
    data = mujoco.MjData(model)
    motor = model.actuator("ip_motor").id
    target = math.radians(10)
    steps = int(0.030 / model.opt.timestep)
    for i in range(1, steps + 1):
        data.ctrl[motor] = target * i / steps
        mujoco.mj_step(model, data)
    assert abs(math.degrees(data.qpos[0] - target)) < 1.0
    M.enable_motor(model, False)
    assert model.opt.disableactuator & (1 << M.MOTOR_GROUP)


@pytest.mark.parametrize("name", [M.THUMB, M.WRIST])
def test_every_element_is_named_and_plain_mujoco_simulates(name):
    model = mujoco.MjModel.from_xml_path(str(M.path(name)))
    for obj, count in (
        ("body", model.nbody),
        ("joint", model.njnt),
        ("geom", model.ngeom),
        ("site", model.nsite),
        ("tendon", model.ntendon),
        ("actuator", model.nu),
        ("sensor", model.nsensor),
        ("equality", model.neq),
    ):
        for i in range(count):
            if obj == "body" and i == 0:
                continue  # the world body
            assert getattr(model, obj)(i).name, f"unnamed {obj} {i} in {name}"
    data = mujoco.MjData(model)
    data.ctrl[0] = -20.0
    for _ in range(500):
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.sensordata))


def test_wrap_geoms_do_not_collide():
    for model in (M.load_thumb(), M.load_wrist()):
        assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)


def test_shipped_models_equal_a_fresh_generation():
    fresh = modelgen.generate(modelgen.read_registry_centroids())
    assert M.path(M.THUMB).read_text() == fresh[M.THUMB]
    assert M.path(M.WRIST).read_text() == fresh[M.WRIST]
    assert "GENERATED by scripts/generate_models.py" in M.path(M.THUMB).read_text()


def test_generate_script_rejects_bad_centroids(tmp_path):
    script = Path(__file__).resolve().parents[1] / "scripts" / "generate_models.py"
    bad = tmp_path / "bad.csv"
    bad.write_text("# muscle: fpl\n")
    proc = subprocess.run(
        [sys.executable, str(script), "--fpl", str(bad), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "bad.csv" in proc.stderr and "posture" in proc.stderr
    assert not (tmp_path / "thumb_ip.xml").exists()


def test_capstan_arcs_stay_between_0_and_180_deg_over_the_ranges():
    ranges = {
        "ip": modelgen.THUMB_RANGE_DEG,
        "flexion": modelgen.WRIST_FLEXION_RANGE_DEG,
        "deviation": modelgen.WRIST_DEVIATION_RANGE_DEG,
    }
    axes = {"ip": (0, 1, 0), "flexion": (0, 1, 0), "deviation": (0, 0, -1)}
    cases = [
        (cap, ranges[joint], not cap.shortens(axes[joint]))
        for entry in registry.MUSCLES.values()
        for joint, cap in entry.capstans.items()
    ]
    assert len(cases) == 11  # FPL: ip; five wrist muscles: deviation, flexion
    for cap, (lo, hi), lengthens in cases:
        for deg in (lo, hi):
            arc = math.degrees(cap.arc(math.radians(deg), lengthens=lengthens))
            assert 5 < arc < 175, (cap.name, deg, arc)
