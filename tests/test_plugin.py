"""The plugin under the edits a MuJoCo user makes every day (issue 30): each keeps every
muscle's force equal to the unedited model's, or is refused when the model is loaded or
its data made, naming the muscle. And what a step may touch: mj_forward changes no state,
ctrl stays the user's, a timestep the coupling cannot follow is warned at the first step."""

import logging
import os
import re
import subprocess
import sys
import textwrap

import mujoco
import numpy as np
import pytest

from forearm_sim import models, registry
from forearm_sim.coupling import callbacks, plugin
from forearm_sim.coupling.simulation import attach_muscles

DT = 1e-3
STEPS = 500  # 0.5 s


@pytest.fixture
def mujoco_log(caplog):
    """MuJoCo's warnings to the ``mujoco`` logger for this test (another test may have
    changed the process's handler)."""
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(logging.getLogger("mujoco").warning)
    with caplog.at_level(logging.WARNING, logger="mujoco"):
        yield caplog
    mujoco.set_mju_user_warning(previous)


def _messages(caplog):
    return [r.getMessage() for r in caplog.records if r.name == "mujoco"]


def _forces(model, names=None, steps=STEPS):
    """Each muscle's force (N, shape (steps,)) over a plain mj_step loop from rest at
    full extension, the stimulation ramped 0 -> 1 over 50 ms."""
    model.opt.timestep = DT
    data = mujoco.MjData(model)
    callbacks.initialize(model, data)
    mujoco.mj_forward(model, data)
    hs = callbacks.muscles_of(model)
    if names is not None:
        hs = [h for h in hs if h.name in names]
    out = {h.name: np.empty(steps) for h in hs}
    for k in range(steps):
        for h in hs:
            data.ctrl[h.stimulation_ctrl] = min(1.0, (k + 0.5) * DT / 0.05)
        mujoco.mj_step(model, data)
        for h in hs:
            out[h.name][k] = -data.actuator_force[h.force_out]
    callbacks.check(model, data)
    return out


@pytest.fixture(scope="module")
def reference():
    """The unedited thumb's force, compiled from its spec."""
    return _forces(models.load_thumb(load="medium"))["fpl"]


@pytest.fixture(scope="module")
def reference_xml():
    """The same through spec.to_xml() (MuJoCo writes 6 digits: the edits below are made to
    that XML)."""
    return _forces(mujoco.MjModel.from_xml_string(models.thumb_spec(load="medium").to_xml()))["fpl"]


def _thumb_xml():
    return models.path(models.THUMB).read_text()


def _edited(xml, old, new, count=1):
    assert xml.count(old) >= 1, old
    return xml.replace(old, new, count)


def _assert_equal(forces, reference):
    assert reference.max() > 10.0  # a contraction, not a resting muscle
    np.testing.assert_allclose(forces, reference, rtol=1e-9, atol=1e-9 * reference.max())


def test_a_motor_inserted_first_keeps_the_force(reference_xml):
    """Was 0 N at every step (the ids in dynprm pointed one actuator off)."""
    spec = models.thumb_spec(load="medium")
    xml = _edited(spec.to_xml(), "<actuator>", '<actuator>\n    <motor name="m0" joint="ip"/>')
    model = mujoco.MjModel.from_xml_string(xml)
    assert model.actuator(0).name == "m0"
    _assert_equal(_forces(model)["fpl"], reference_xml)


def test_a_multi_control_actuator_first_keeps_the_force(reference_xml):
    """MuJoCo 4.1's nu counts controls: a dcmotor with two inputs ahead of the muscle
    moves every later actuator's ctrl off its id (the callbacks read ctrl[actuator id]
    and sized the actuator arrays by nu)."""
    spec = models.thumb_spec(load="medium")
    xml = spec.to_xml()
    xml = _edited(
        xml,
        "<worldbody>",
        '<worldbody>\n    <body name="cart" pos="1 0 0"><joint name="slide" type="slide"/>'
        '<geom size="0.01" mass="1" contype="0" conaffinity="0"/></body>',
    )
    xml = _edited(
        xml,
        "<actuator>",
        '<actuator>\n    <dcmotor name="dc" joint="slide" motorconst="1" resistance="1" '
        'input="pos vel" controller="10 0 5"/>',
    )
    model = mujoco.MjModel.from_xml_string(xml)
    assert model.actuator_ctrlnum[0] == 2 and model.nu == model.nactuator + 1
    h = callbacks.muscle(model, "fpl")
    assert h.stimulation_ctrl == h.stimulation_id + 1
    _assert_equal(_forces(model)["fpl"], reference_xml)


def _parent(prefixes):
    child = models.thumb_spec(load="medium")
    parent = mujoco.MjSpec()
    parent.option.timestep = child.option.timestep
    parent.option.integrator = child.option.integrator
    parent.option.gravity = child.option.gravity
    parent.option.disableactuator = child.option.disableactuator  # the thumb's motor is off
    for k, prefix in enumerate(prefixes):
        frame = parent.worldbody.add_frame()
        frame.pos = [0.0, 0.5 * k, 0.0]
        frame.attach_body(models.thumb_spec(load="medium").body("forearm"), prefix, "")
    return parent


def test_the_thumb_attached_into_a_parent_spec_with_a_prefix_keeps_the_force(reference):
    """Was 0 N (the attached muscle's ids pointed at the parent's actuators)."""
    model = _parent(["c_"]).compile()
    assert callbacks.muscle_names(model) == ["c_fpl"]
    _assert_equal(_forces(model)["c_fpl"], reference)


def test_two_thumbs_attached_with_two_prefixes_keep_their_forces(reference):
    model = _parent(["a_", "b_"]).compile()
    assert callbacks.muscle_names(model) == ["a_fpl", "b_fpl"]
    forces = _forces(model)
    _assert_equal(forces["a_fpl"], reference)
    _assert_equal(forces["b_fpl"], reference)


def _copied(xml, name="fpl2", *, numeric=True):
    """The thumb with its muscle block copied onto a second tendon ``name`` (the sites and
    wrap of the first, so the same path)."""
    tendon = re.search(r'(    <spatial name="fpl".*?</spatial>)', xml, re.S).group(1)
    xml = _edited(xml, tendon, tendon + "\n" + tendon.replace('name="fpl"', f'name="{name}"'))
    block = re.search(
        r'(    <general name="fpl" .*?<general name="fpl_cc_length"[^>]*/>)', xml, re.S
    )
    copy = block.group(1).replace('"fpl', f'"{name}')
    xml = _edited(xml, block.group(1), block.group(1) + "\n" + copy)
    xml = _edited(
        xml,
        '<instance name="fpl_activation"/>',
        f'<instance name="fpl_activation"/>\n      <instance name="{name}_activation"/>',
    )
    if numeric:
        num = re.search(r'(    <numeric name="forearm_sim:fpl".*?/>)', xml, re.S).group(1)
        xml = _edited(xml, num, num + "\n" + num.replace("forearm_sim:fpl", f"forearm_sim:{name}"))
    return xml


def test_a_muscle_copied_onto_a_second_tendon_is_refused_at_load_naming_it():
    """Was 0 N for both muscles. Its numeric holds fpl's parameters (and fpl's length
    offset): refused when the model is compiled, naming the copy."""
    xml = _copied(models.thumb_spec(load="medium").to_xml())
    with pytest.raises(ValueError, match="plugin->init failed") as e:
        mujoco.MjModel.from_xml_string(xml)
    assert "actuator fpl2_activation holds another muscle's parameters" in str(e.value)


def test_a_copied_muscle_given_its_parameters_by_attach_steps_and_leaves_the_first_alone(
    reference_xml,
):
    """The copy with an empty numeric (as coupling.add_muscle writes one) loads; attach
    gives it parameters; either muscle stimulated alone (the other at rest, exerting
    none) gives the unedited model's force."""
    xml = _copied(models.thumb_spec(load="medium").to_xml())
    xml = re.sub(
        r'(<numeric name="forearm_sim:fpl2" size="82"\s+data=")[^"]*"',
        lambda m: m.group(1) + " ".join(["0"] * 82) + '"',
        xml,
    )
    model = mujoco.MjModel.from_xml_string(xml)
    posture = registry.muscle("fpl").reference_posture
    callbacks.attach(model, {"fpl2": _fpl()}, postures={"fpl2": posture})
    _assert_equal(_forces(model, names=["fpl"])["fpl"], reference_xml)  # fpl2 at rest
    _assert_equal(_forces(model, names=["fpl2"])["fpl2"], reference_xml)  # the same path


def _fpl(**changes):
    return registry.muscle("fpl").musculotendon(changes=changes or None)


def test_a_copied_muscle_without_its_numeric_is_refused_naming_it():
    xml = _copied(models.thumb_spec(load="medium").to_xml(), numeric=False)
    with pytest.raises(ValueError, match="plugin->init failed") as e:
        mujoco.MjModel.from_xml_string(xml)
    assert "actuator fpl2_activation has no custom numeric" in str(e.value)


@pytest.mark.parametrize(
    "old, new, said",
    [
        ('dyntype="user" actearly="true"/>', 'dyntype="user"/>', 'actearly="true"'),
        (
            '<general name="fpl_cc_length" tendon="fpl" dyntype="user" gainprm="0"/>',
            "",
            "has no actuator <muscle>_cc_length",
        ),
        (
            '<general name="fpl_stimulation" tendon="fpl" gainprm="0" ctrlrange="0 1"/>',
            "",
            "has no actuator <muscle>_stimulation",
        ),
        ('<general name="fpl" tendon="fpl"', '<general name="fpl" tendon="fpl" gear="2"', "gear 1"),
        (
            'tendon="fpl" actdim="1"/>',
            'tendon="fpl"/>',
            "must act on a tendon with actdim 1",
        ),
        (
            '<numeric name="forearm_sim:fpl"',
            '<numeric name="forearm_sim_fpl"',
            "has no custom numeric forearm_sim:<muscle>",
        ),
    ],
    ids=["no actearly", "no cc actuator", "no stimulation", "gear 2", "no actdim", "no numeric"],
)
def test_missing_or_wrong_parts_are_refused_at_load_naming_the_muscle(old, new, said):
    xml = _edited(_thumb_xml(), old, new)
    with pytest.raises(ValueError, match="plugin->init failed") as e:
        mujoco.MjModel.from_xml_string(xml)
    assert "actuator fpl_activation" in str(e.value) and said in str(e.value), str(e.value)


def test_garbage_or_missing_dynprm_and_biasprm_keep_the_force(reference):
    """Was inert without a warning (the ids lived in dynprm); nothing reads them now."""
    spec = models.thumb_spec(load="medium")
    for name in ("fpl", "fpl_stimulation", "fpl_activation", "fpl_cc_length"):
        spec.actuator(name).dynprm = [7.0, -3.0, 1e300, 99, 0, 0, 0, 0, 0, 0]
    spec.actuator("fpl").biasprm = [5.0, 1.0, 2.0, 0, 0, 0, 0, 0, 0, 0]
    _assert_equal(_forces(spec.compile())["fpl"], reference)


def test_a_tendon_that_does_not_exist_is_refused_at_load():
    xml = _edited(
        _thumb_xml(), '<general name="fpl" tendon="fpl"', '<general name="fpl" tendon="nope"'
    )
    with pytest.raises(
        ValueError, match="transmission target 'nope' not found in actuator 0\nElement name 'fpl'"
    ):
        mujoco.MjModel.from_xml_string(xml)


def test_mj_forward_changes_no_state_and_ctrl_stays_the_users():
    """Was: mj_forward moved act (the force's velocity gain, -3.637 -> -3.664) and the
    force actuator's ctrl; after a step ctrl held [-F, u, status, 0, 0]."""
    model = models.load_thumb(load="medium")
    model.opt.timestep = DT
    data = mujoco.MjData(model)
    callbacks.initialize(model, data)
    h = callbacks.muscle(model, "fpl")
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    size = mujoco.mj_stateSize(model, spec)
    peak = 0.0
    for k in range(200):
        data.ctrl[:] = 0.0
        data.ctrl[h.stimulation_ctrl] = min(1.0, k * DT / 0.05)
        before, after = np.empty(size), np.empty(size)
        mujoco.mj_getState(model, data, before, spec)
        mujoco.mj_forward(model, data)
        mujoco.mj_forward(model, data)
        mujoco.mj_getState(model, data, after, spec)
        np.testing.assert_array_equal(after, before)
        written = data.ctrl.copy()
        mujoco.mj_step(model, data)
        np.testing.assert_array_equal(data.ctrl, written)
        peak = max(peak, -data.actuator_force[h.force_out])
    assert peak > 10.0
    assert data.act[model.actuator_actadr[h.force_id]] == 0.0  # held by the plugin


@pytest.mark.parametrize("dt", [0.03, 0.0, -1e-3])
def test_a_timestep_the_coupling_cannot_follow_is_warned_at_the_first_plain_step(dt, mujoco_log):
    """Was: 0.03 s stepped on without a word (the thumb at 465 rad after 1 s)."""
    model = models.load_thumb(load="medium")
    data = mujoco.MjData(model)
    callbacks.initialize(model, data)
    model.opt.timestep = dt
    h = callbacks.muscle(model, "fpl")
    data.ctrl[h.stimulation_ctrl] = 1.0
    mujoco.mj_step(model, data)
    messages = _messages(mujoco_log)
    assert messages == [
        "forearm-sim: the Hill muscle fpl needs a timestep > 0 and at most 0.016 s (16 ms) "
        "and exerts no force"
    ]
    assert data.warning[mujoco.mjtWarning.mjWARN_BADCTRL].lastinfo == h.rate_ids[0]
    assert data.actuator_force[h.force_out] == 0.0
    with pytest.raises(ValueError, match="timestep must be > 0 and at most 0.016 s"):
        callbacks.check(model, data)


def test_an_attach_after_the_data_was_made_reaches_the_step():
    """The plugin decodes the parameters once per data, again only when the numeric
    changes (an attach after the data was made): the data made before the attach steps
    as one made after it, and not as the unchanged model."""
    model, unchanged = models.load_thumb(load="medium"), models.load_thumb(load="medium")
    for m in (model, unchanged):
        m.opt.timestep = DT
    before = mujoco.MjData(model)
    callbacks.initialize(model, before)
    h = callbacks.muscle(model, "fpl")
    before.ctrl[h.stimulation_ctrl] = 1.0
    for _ in range(50):
        mujoco.mj_step(model, before)
    po = registry.parameters("fpl").max_isometric_force
    attach_muscles(model, {"fpl": _fpl(max_isometric_force=po / 2)})
    after, old = mujoco.MjData(model), mujoco.MjData(unchanged)
    for d in (after, old):
        mujoco.mj_copyData(d, model, before)
    forces = {id(d): [] for d in (before, after, old)}
    for _ in range(50):
        for m, d in ((model, before), (model, after), (unchanged, old)):
            mujoco.mj_step(m, d)
            forces[id(d)].append(-d.actuator_force[h.force_out])
    np.testing.assert_array_equal(forces[id(before)], forces[id(after)])
    assert forces[id(before)][20] < 0.9 * forces[id(old)][20]  # 21 N against 28 N


def test_a_model_file_loads_through_the_package_and_says_what_to_import_when_not():
    """Was MuJoCo's "plugin forearm_sim.hill not found" alone; `import forearm_sim` was
    not enough."""
    code = f"""
        import mujoco
        path = {str(models.path(models.THUMB))!r}
        try:
            mujoco.MjModel.from_xml_path(path)
        except ValueError as e:
            print("plain:", "plugin forearm_sim.hill not found" in str(e))
        import forearm_sim
        print("load_model:", forearm_sim.load_model(path).nu)
        forearm_sim.register_plugin()
        print("after register:", mujoco.MjModel.from_xml_path(path).nu)
    """
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[:3] == ["plain: True", "load_model: 5", "after register: 5"]


def test_the_missing_plugin_error_names_what_to_import():
    error = ValueError("Error: plugin forearm_sim.hill not found\nElement 'plugin', line 14")
    explained = plugin.explain_missing_plugin(error)
    assert isinstance(explained, ValueError)
    assert str(explained).endswith(
        "forearm-sim: the model uses the MuJoCo plugin 'forearm_sim.hill', which "
        "forearm-sim registers when imported: 'import forearm_sim.models' (or call "
        "forearm_sim.register_plugin()) before loading it with mujoco"
    )
    other = ValueError("Error: something else")
    assert plugin.explain_missing_plugin(other) is other


def test_the_hand_written_two_muscle_example_of_the_docs_loads_and_steps():
    page = (models.MODELS_DIR.parent / "docs" / "mujoco.md").read_text()
    xml = textwrap.dedent(re.search(r'TWO_MUSCLES = """\n(.*?)"""', page, re.S).group(1))
    model = mujoco.MjModel.from_xml_string(xml)
    assert callbacks.muscle_names(model) == ["flexor", "extensor"]
    fpl = registry.muscle("fpl").musculotendon()
    callbacks.attach(model, {"flexor": fpl, "extensor": fpl}, reference_qpos={"hinge": 0.0})
    data = mujoco.MjData(model)
    callbacks.initialize(model, data)
    flexor = callbacks.muscle(model, "flexor")
    for _ in range(100):
        data.ctrl[flexor.stimulation_ctrl] = 1.0
        mujoco.mj_step(model, data)
    callbacks.check(model, data)
    assert -data.actuator_force[flexor.force_out] > 50.0
    assert data.qpos[0] > 0.05  # the flexor (coef -0.008) turns the hinge positive


def test_a_step_allocates_nothing():
    """Was four heap allocations per muscle step (the parameter decode, the step's three
    outputs)."""
    code = """
        import mujoco
        from numba.core.runtime import rtsys
        from forearm_sim import models
        from forearm_sim.coupling import callbacks
        m = models.load_wrist()
        d = mujoco.MjData(m)
        callbacks.initialize(m, d)
        for h in callbacks.muscles_of(m):
            d.ctrl[h.stimulation_ctrl] = 0.6
        for _ in range(10):
            mujoco.mj_step(m, d)
        before = rtsys.get_allocation_stats()
        for _ in range(200):
            mujoco.mj_step(m, d)
        after = rtsys.get_allocation_stats()
        callbacks.check(m, d)
        print(after.alloc - before.alloc, after.free - before.free)
    """
    env = {**os.environ, "NUMBA_NRT_STATS": "1"}
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, env=env
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["0", "0"]
