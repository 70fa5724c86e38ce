"""The muscle registry: a new wrist muscle is a registry entry plus its data.

The synthetic muscle ``syn`` is a flexor-ulnar deviator: ECRB's centroid file mirrored to
the palmar-ulnar side, capstans of 12 mm (flexion) and 9 mm (deviation) on the palmar and
ulnar sides, parameters scaled from FPL by its centroids. Nothing in the experiments, the
CLI or the tasks is edited: the model is regenerated into a temporary models folder.
"""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest
from conftest import cli_in_process
from numpy.testing import assert_allclose

from forearm_sim import models as M
from forearm_sim import registry
from forearm_sim.experiments import backhand as bh
from forearm_sim.experiments import mujoco_runs as X
from forearm_sim.geometry import modelgen
from forearm_sim.geometry.paths import Capstan
from forearm_sim.muscle.parameters import ActivationPreset
from forearm_sim.muscle.scaling import muscle_from_centroids

FLEXION_ARM, DEVIATION_ARM = 0.012, 0.009  # m


def _mirrored_centroids(path):
    """ECRB's centroids mirrored through the limb axis (radial-dorsal -> ulnar-palmar)."""
    src = registry.muscle("ecrb").centroid_path().read_text().splitlines()
    out = []
    for line in src:
        if line.startswith("# muscle:"):
            out.append("# muscle: syn")
            continue
        if line.startswith("#") or line.startswith("position_mm"):
            out.append(line)
            continue
        cells = line.split(",")
        for i in (1, 2, 4, 5):  # muscle_x, muscle_y, tendon_x, tendon_y
            if cells[i]:
                cells[i] = f"{-float(cells[i]):.4f}"
        out.append(",".join(cells))
    path.write_text("\n".join(out) + "\n")
    return path


def _entry(centroids) -> registry.MuscleEntry:
    return registry.MuscleEntry(
        name="syn",
        full_name="synthetic flexor carpi ulnaris",
        model=registry.Model.WRIST,
        joint="flexion",
        parameters=lambda: muscle_from_centroids(
            centroids, name="syn", fiber_to_muscle=0.38, anchor_at_path_length=True
        ),
        rule="scaled from FPL by its centroids (test)",
        centroids=centroids,
        capstans={
            "deviation": Capstan(
                name="syn_rud",
                radius=DEVIATION_ARM,
                e1=(1, 0, 0),
                e2=(0, -1, 0),
                axial=0.010,
                arc0=math.radians(80.0),
                approach=0.025,
            ),
            "flexion": Capstan(
                name="syn_fe",
                radius=FLEXION_ARM,
                e1=(1, 0, 0),
                e2=(0, 0, -1),
                axial=-0.010,
                arc0=math.radians(90.0),
                approach=0.005,
            ),
        },
        insertion=(0.035, -0.006, -0.010),
        reference_posture={"flexion": 0.0, "deviation": 0.0},
        activation=ActivationPreset.ISOMETRIC,
    )


@pytest.fixture(scope="module")
def syn_models(tmp_path_factory):
    """The registry with ``syn`` and the models regenerated with it (in a temp folder)."""
    tmp = tmp_path_factory.mktemp("syn")
    entry = _entry(_mirrored_centroids(tmp / "syn_centroids.csv"))
    models = tmp / "models"
    models.mkdir()
    with registry.registered(entry):
        for name, xml in modelgen.generate(modelgen.read_registry_centroids()).items():
            (models / name).write_text(xml)
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(M, "MODELS_DIR", models)
            yield entry


def _jacobian_at_neutral(muscle):
    model = M.load_wrist()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return M.moment_arms(model, data, muscle)


def test_registry_lists_the_shipped_muscles_and_rejects_unknown_ones():
    assert registry.names() == ("fpl", "ecrb", "ecrl", "ecu", "fcr", "fcu")
    assert registry.names("wrist") == ("ecrb", "ecrl", "ecu", "fcr", "fcu")
    with pytest.raises(
        ValueError, match="unknown muscle 'pl'; choose one of fpl, ecrb, ecrl, ecu, fcr, fcu"
    ):
        registry.muscle("pl")
    with pytest.raises(ValueError, match="joint 'ip' is not in the wrist model"):
        registry.MuscleEntry(**{**registry.muscle("ecrb").__dict__, "name": "x", "joint": "ip"})


def test_a_taken_name_is_refused():
    with pytest.raises(ValueError, match="a muscle named 'ecrb' is already registered"):
        registry.register(registry.muscle("ecrb"))


def test_generated_wrist_carries_the_new_muscle_with_signs_from_its_path(syn_models):
    assert registry.names("wrist") == ("ecrb", "ecrl", "ecu", "fcr", "fcu", "syn")
    syn, ecrb = _jacobian_at_neutral("syn"), _jacobian_at_neutral("ecrb")
    # The capstans give the moment arms to 1e-4 relative; the signs are the path's:
    # flexion and ulnar deviation shorten the palmar-ulnar muscle, lengthen ECRB.
    assert_allclose(syn["flexion"], -FLEXION_ARM, rtol=1e-4)
    assert_allclose(syn["deviation"], -DEVIATION_ARM, rtol=1e-4)
    assert_allclose(ecrb["flexion"], 0.015, rtol=1e-4)
    assert_allclose(ecrb["deviation"], 0.0117, rtol=1e-4)


def test_stimulation_experiment_runs_the_new_muscle(syn_models, capsys, tmp_path):
    r = X.stimulate(muscle="syn")
    c, s = r.columns, r.summary
    # Locked wrist: each lock holds sum_i F_i dL_i/dθ (the muscle torque is -F dL/dθ).
    # ECRB is attached but not stimulated; its (passive) force counts too.
    arms = {m: _jacobian_at_neutral(m) for m in registry.names("wrist")}
    k = int(np.argmax(c["syn_force_N"]))
    for joint in ("flexion", "deviation"):
        expected = sum(c[f"{m}_force_N"][k] * arms[m][joint] for m in arms)
        assert_allclose(c[f"{joint}_constraint_torque_Nm"][k], expected, rtol=2e-3)
    # A flexor-ulnar muscle: negative extension and radial-deviation torques.
    assert s["peak_extension_torque_Nm"] < -0.5 and s["peak_deviation_torque_Nm"] < -0.3
    assert_allclose(s["moment_arm_ratio"], FLEXION_ARM / DEVIATION_ARM, rtol=1e-12)
    assert_allclose(s["torque_ratio"], FLEXION_ARM / DEVIATION_ARM, rtol=5e-3)
    assert_allclose(
        s["peak_extension_transducer_force_N"], s["peak_extension_torque_Nm"] / 0.055, rtol=1e-12
    )
    # Lengths add up: CC + SECf stretch + tendon = musculotendon.
    total = c["syn_cc_length_m"] + c["syn_secf_stretch_m"] + c["syn_tendon_length_m"]
    assert_allclose(total, c["syn_mtu_length_m"], rtol=0, atol=1e-9)
    assert "thesis_measured_torque_ratio_peak" not in s  # ECRB's thesis numbers only
    # The CLI takes it from the registry too.
    rc, err = cli_in_process(capsys, "stimulate", "--muscle", "syn", "--out", tmp_path / "o")
    assert rc == 0, err
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["muscle"] == "syn"


def test_backhand_replay_drives_the_muscles_with_emg_by_name(syn_models):
    s = bh.builtin_stroke("advanced")
    ecrb_u = s.emg["ecrb"]
    stroke = bh.Stroke(
        s.kin_time, s.flexion, s.deviation, s.emg_time, {"syn": 0.5 * ecrb_u}, impact=s.impact
    )
    replays = bh.replay_all(stroke, [bh.Variant.DYNAMIC])
    cols = bh.columns(replays)
    syn, ecrb = replays["syn"][bh.Variant.DYNAMIC], replays["ecrb"][bh.Variant.DYNAMIC]
    assert syn.driven and not ecrb.driven
    assert ecrb.force is None  # not driven: no force at all, not zeros
    assert "dynamic_syn_force_N" in cols and "syn_stimulation" in cols
    assert "dynamic_ecrb_force_N" not in cols and "ecrb_stimulation" not in cols
    assert "dynamic_ecrb_length_change_from_rest_m" in cols
    # Each path's length change is its moment arm times the rotation (constant-moment-arm
    # capstans): the flexor-ulnar muscle shortens as the wrist flexes and deviates
    # ulnarly, ECRB lengthens.
    for r, arm_fe, arm_dev in ((syn, -FLEXION_ARM, -DEVIATION_ARM), (ecrb, 0.015, 0.0117)):
        assert_allclose(r.extension_arm, arm_fe, rtol=1e-4)
        assert_allclose(r.deviation_arm, arm_dev, rtol=1e-4)
        # from the reference posture (0, 0): change = r_fe θ_fe + r_dev θ_dev, to 10 µm
        expected = arm_fe * r.flexion + arm_dev * r.deviation
        assert_allclose(r.length_change_from_rest, expected, rtol=0, atol=1e-5)
        assert r.excursion_check_m < 1e-5
    summary = bh.summary(replays, stroke)["muscles"]
    assert summary["ecrb"]["driven"] is False and summary["syn"]["driven"] is True
    assert "peak_force_N" not in summary["ecrb"]["dynamic"]
    assert summary["syn"]["dynamic"]["peak_force_N"] > 0
    assert_allclose(
        summary["ecrb"]["dynamic"]["min_length_change_from_rest_mm"],
        ecrb.length_change_from_rest.min() * 1e3,
    )
