"""The Hill actuator inside MuJoCo: force bookkeeping, self-describing models, the native
callbacks, resets, warnings, integrators, several muscles."""

import copy
import functools
import gc
import logging
import math
import pickle
import subprocess
import sys
import tempfile
import textwrap

import mujoco
import numpy as np
import pytest
from numpy.testing import assert_allclose

from forearm_sim import models as mjcf
from forearm_sim import registry, thesis
from forearm_sim.coupling import callbacks
from forearm_sim.coupling.simulation import Rig, run, step_checked
from forearm_sim.errors import MujocoWarningError, MuscleStateError
from forearm_sim.muscle.activation import activation_step
from forearm_sim.muscle.musculotendon import N_PARAMS, Musculotendon
from forearm_sim.muscle.parameters import fpl


@pytest.fixture
def thumb():
    rig = Rig.thumb(load="medium", activation="isometric")
    yield rig
    rig.close()


@pytest.fixture
def wrist():
    rig = Rig.wrist(activation="isometric")
    yield rig
    rig.close()


def steps(rig, n, u, name="fpl", data=None, model=None):
    model, data = model or rig.model, data or rig.data
    sid = callbacks.muscle(model, name).stimulation_id
    for _ in range(n):
        data.ctrl[sid] = u
        step_checked(model, data)
    mujoco.mj_forward(model, data)


@pytest.mark.parametrize("u", [0.3, 0.6, 1.0])
def test_isometric_steady_torque_is_act_fl_po_r(thumb, u):
    thumb.reset({"ip": thesis.FPL_OPTIMAL_ANGLE})
    thumb.lock("ip_lock", angle=thesis.FPL_OPTIMAL_ANGLE)
    steps(thumb, 3000, u)  # 1.5 s
    h = thumb.muscles["fpl"]
    p = h.muscle.params
    s = h.state(thumb.data)
    fl = h.muscle.force_length_factor(s.cc_length, h.mtu_length(thumb.data))
    expected = s.activation * fl * p.max_isometric_force * thesis.FPL_IP_MOMENT_ARM
    assert_allclose(s.activation, u, rtol=1e-6)
    assert_allclose(-thumb.lock_torque("ip"), expected, rtol=2e-3)  # the lock's reading


def test_force_reaches_mujoco_and_torque_is_force_times_moment_arm(wrist):
    wrist.reset()
    wrist.lock("flexion_lock", angle=0.0)
    wrist.lock("deviation_lock", angle=0.0)
    steps(wrist, 400, 0.5, name="ecrb")
    m, d, h = wrist.model, wrist.data, wrist.muscles["ecrb"]
    f = h.force(d)
    assert f > 10
    # At the current velocity the force actuator carries exactly -F (its velocity gain
    # and bias cancel); so do the sensor and the joint torques.
    assert_allclose(d.actuator_force[h.force_id], -f, rtol=1e-12)
    assert_allclose(d.sensordata[m.sensor("ecrb_force").adr[0]], -f, rtol=1e-12)
    torques = callbacks.joint_torques(m, d, h)
    assert_allclose(d.qfrc_actuator, torques, rtol=1e-9, atol=1e-12)
    fe, dev = wrist.joint("flexion")[1], wrist.joint("deviation")[1]
    assert_allclose(torques[[fe, dev]], -f * np.array([15.0e-3, 11.7e-3]), rtol=1e-3)


def test_forward_and_extra_forwards_do_not_integrate_twice(thumb):
    thumb.reset({"ip": 0.3})
    a = copy.copy(thumb.data)
    sid = thumb.muscles["fpl"].stimulation_id
    for _ in range(200):
        for d in (thumb.data, a):
            d.ctrl[sid] = 0.7
        mujoco.mj_step(thumb.model, thumb.data)
        mujoco.mj_step(thumb.model, a)
        for _ in range(3):  # extra forwards on one copy only
            mujoco.mj_forward(thumb.model, a)
    # The muscle state and the motion agree bit for bit; only the force's velocity gain
    # (rewritten by every forward from the current state) was refreshed on the copy.
    state = list(thumb.muscles["fpl"].act_adr)
    np.testing.assert_array_equal(a.act[state], thumb.data.act[state])
    np.testing.assert_array_equal(a.qpos, thumb.data.qpos)
    np.testing.assert_array_equal(a.qvel, thumb.data.qvel)


# --- item 1: copies carry their muscles ------------------------------------------------------


def _integration_state(model, data):
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    out = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, out, spec)
    return out


def _xml_copy(model, data, tmp_path):
    path = tmp_path / "saved.xml"
    mujoco.mj_saveLastXML(str(path), model)
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    mujoco.mj_setState(m, d, _integration_state(model, data), mujoco.mjtState.mjSTATE_INTEGRATION)
    return m, d


def _spec_copy(model, data, tmp_path):
    path = tmp_path / "saved.xml"
    mujoco.mj_saveLastXML(str(path), model)
    m = mujoco.MjSpec.from_file(str(path)).compile()
    d = mujoco.MjData(m)
    mujoco.mj_setState(m, d, _integration_state(model, data), mujoco.mjtState.mjSTATE_INTEGRATION)
    return m, d


COPIES = {
    "copy.copy": lambda m, d, _: (copy.copy(m), copy.copy(d)),
    "pickle": lambda m, d, _: pickle.loads(pickle.dumps((m, d))),
    "saveLastXML": _xml_copy,
    "MjSpec": _spec_copy,
}


@pytest.mark.parametrize("how", list(COPIES))
def test_copies_of_a_model_step_its_muscles_as_the_original(how, tmp_path):
    # Loaded from XML, as mj_saveLastXML needs; attached with another activation preset
    # than the file's, which the copies must carry.
    model = mujoco.MjModel.from_xml_path(str(mjcf.path(mjcf.THUMB)))
    (h,) = callbacks.attach(
        model,
        {"fpl": Musculotendon(fpl(), "isometric")},
        reference_qpos=registry.muscle("fpl").reference_posture,
    )
    data = mujoco.MjData(model)
    data.qpos[0] = 0.4
    mjcf.set_lock(model, data, "ip_lock", active=True)  # towards 0.52 rad, then isometric
    callbacks.initialize(model, data)
    steps(None, 100, 0.8, model=model, data=data)
    m, d = COPIES[how](model, data, tmp_path)
    steps(None, 300, 0.8, model=model, data=data)
    steps(None, 300, 0.8, model=m, data=d)
    exact = how in ("copy.copy", "pickle")
    # XML keeps 6 digits of the geometry (the muscle's numbers are kept exactly).
    tol = dict(rtol=0, atol=0) if exact else dict(rtol=1e-5, atol=1e-8)
    assert_allclose(d.act, data.act, **tol)
    assert_allclose(d.qpos, data.qpos, **tol)
    hc = callbacks.muscle(m, "fpl")
    np.testing.assert_array_equal(hc.packed, h.muscle.packed)
    assert_allclose(hc.force(d), h.force(data), rtol=1e-6)
    assert h.force(data) > 10.0
    assert 0 < d.act[hc.act_adr[0]] <= 1.0  # never integrating stale rates past 1


@pytest.mark.parametrize("share_model", [False, True])
@pytest.mark.parametrize("copy_legacy", [False, True])
@pytest.mark.parametrize("legacy", [False, True])
def test_dm_control_physics_copy_carries_the_muscles(legacy, copy_legacy, share_model):
    from forearm_sim.tasks import wrist as wrist_task

    physics = wrist_task.make_physics()
    physics.legacy_step = legacy
    physics.reset()
    physics.initialize_muscles(0.0)
    physics.set_stimulation("ecrb", 1.0)
    physics.step(200)
    clone = physics.copy(share_model=share_model)
    assert clone.legacy_step == legacy
    # A copy stepped in the other mode too: the two modes take the same steps (legacy
    # finishes each with mj_step1), but dm_control's copy leaves actuator_velocity 0 (a
    # forward with actuation disabled), which the muscle's force must not depend on.
    clone.legacy_step = copy_legacy
    for p in (physics, clone):
        p.set_stimulation("ecrb", 1.0)
        p.step(400)
    for field in ("qpos", "qvel", "act"):
        np.testing.assert_array_equal(getattr(clone.data, field), getattr(physics.data, field))
    if copy_legacy == legacy:  # else the tendon length read is one step apart
        assert clone.muscle_force("ecrb") == physics.muscle_force("ecrb")
    assert clone.muscle_force("ecrb") > 10.0
    assert 0 < clone.muscle_reading("ecrb").activation <= 1.0
    with pytest.raises(KeyError, match="model 'wrist' has no Hill muscle 'fpl' .it has: ecrb"):
        clone.muscle_force("fpl")


@pytest.mark.parametrize("copy_legacy", [False, True])
def test_a_plain_dm_control_copy_steps_like_the_original(copy_legacy):
    """dm_control's own Physics of the model file (not the tasks' subclass) in the mode a
    Physics starts in and the one an Environment sets (issue 20, item 4: a copy stepped
    with legacy_step=True drifted by 3.5 mrad in 40 steps)."""
    from dm_control.mujoco import Physics

    physics = Physics.from_xml_path(str(mjcf.path("thumb_ip.xml")))
    physics.legacy_step = False
    u = physics.model.actuator("fpl_stimulation").id
    for _ in range(30):
        physics.data.ctrl[u] = 0.8
        physics.step()
    clone = physics.copy()
    clone.legacy_step = copy_legacy
    for p in (physics, clone):
        for k in range(40):
            p.data.ctrl[u] = 0.8 if k < 20 else 0.1
            p.step()
    for field in ("qpos", "qvel", "act"):
        np.testing.assert_array_equal(getattr(clone.data, field), getattr(physics.data, field))
    assert abs(physics.data.qpos[0]) > 0.1  # it moved


def test_attach_writes_the_muscle_into_the_model_and_the_layout_follows_n_params(thumb):
    h = thumb.muscles["fpl"]
    nid = thumb.model.numeric("forearm_sim:fpl").id
    adr = thumb.model.numeric_adr[nid]
    assert thumb.model.numeric_size[nid] == 2 + 4 * (N_PARAMS + 1)
    data = thumb.model.numeric_data[adr : adr + callbacks.NUMERIC_SIZE]
    assert data[callbacks.H_NPARAMS] == N_PARAMS
    assert np.all(data == np.round(data)) and np.all((0 <= data[2:]) & (data[2:] < 2**16))
    np.testing.assert_array_equal(callbacks.decode(data[2:])[:-1], h.muscle.packed)
    # The model described by its numeric alone (as a copy sees it) knows the same muscle.
    assert callbacks.muscle(copy.copy(thumb.model), "fpl").muscle is h.muscle


# --- item 2: stepping never drifts ------------------------------------------------------------


def test_plain_mj_step_anywhere_steps_the_muscle_whatever_the_global_callbacks_hold(thumb):
    """The muscle is an actuator plugin: MuJoCo's global mjcb_act_dyn/mjcb_act_bias, which
    another library may set, neither step it nor change its force."""
    thumb.reset({"ip": 0.3})
    h = thumb.muscles["fpl"]
    ref = copy.copy(thumb.data)
    steps(thumb, 200, 1.0)  # run-loop stepping, checked
    for _ in range(200):  # a user's bare mujoco.mj_step, no context manager
        ref.ctrl[h.stimulation_id] = 1.0
        mujoco.mj_step(thumb.model, ref)
    mujoco.mj_forward(thumb.model, ref)
    np.testing.assert_array_equal(ref.act, thumb.data.act)
    other = copy.copy(thumb.data)
    mujoco.set_mjcb_act_dyn(lambda m, d, i: 123.0)  # another library's callbacks
    mujoco.set_mjcb_act_bias(lambda m, d, i: -456.0)
    try:
        for _ in range(100):
            mujoco.mj_step(thumb.model, other)
    finally:
        mujoco.set_mjcb_act_dyn(None)
        mujoco.set_mjcb_act_bias(None)
    for _ in range(100):
        mujoco.mj_step(thumb.model, thumb.data)
    np.testing.assert_array_equal(other.act, thumb.data.act)
    np.testing.assert_array_equal(other.qpos, thumb.data.qpos)
    np.testing.assert_array_equal(other.actuator_force, thumb.data.actuator_force)
    callbacks.check(thumb.model, thumb.data)


# --- item 3: the registry -----------------------------------------------------------------------


def test_registry_holds_models_weakly_and_checks_the_model_at_an_address():
    gc.collect()
    n0 = len(callbacks._REGISTRY)
    for _ in range(20):
        Rig.thumb()  # never closed
    gc.collect()
    assert len(callbacks._REGISTRY) == n0
    plain = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
    assert callbacks.muscles_of(plain) == []
    model = mjcf.load_thumb()
    assert [h.name for h in callbacks.muscles_of(model)] == ["fpl"]
    # A different model object at a remembered address is looked up afresh.
    entry = callbacks._REGISTRY._entries[model._address]
    callbacks._REGISTRY._entries[plain._address] = entry
    assert callbacks.muscles_of(plain) == []


def test_ids_out_of_range_are_refused_natively_and_raised(thumb):
    thumb.reset()
    act = thumb.muscles["fpl"].rate_ids[0]
    thumb.model.actuator_dynprm[act, callbacks.P_CC] = 99  # no actuator 99
    thumb.data.ctrl[thumb.muscles["fpl"].stimulation_id] = 1.0
    before = thumb.data.act.copy()
    mujoco.mj_step(thumb.model, thumb.data)
    np.testing.assert_array_equal(thumb.data.act, before)  # inert, nothing written out of range
    assert thumb.data.warning[mujoco.mjtWarning.mjWARN_BADCTRL].lastinfo == act
    with pytest.raises(MuscleStateError, match="muscle fpl does not match its model"):
        callbacks.check(thumb.model, thumb.data)


# --- item 4: resets and MuJoCo warnings --------------------------------------------------------


def test_a_zeroed_state_is_reinitialised_at_rest_not_left_dead(thumb):
    thumb.reset({"ip": 0.3})
    steps(thumb, 100, 1.0)
    mujoco.mj_resetData(thumb.model, thumb.data)  # as MuJoCo's auto-reset does
    h = thumb.muscles["fpl"]
    thumb.data.ctrl[h.stimulation_id] = 1.0
    mujoco.mj_step(thumb.model, thumb.data)
    p = h.muscle.activation
    dt = thumb.model.opt.timestep
    assert_allclose(
        h.state(thumb.data).activation, activation_step(0.0, 1.0, dt, p.tau_rise, p.tau_fall)
    )
    fresh = copy.copy(thumb.data)
    mujoco.mj_resetData(thumb.model, fresh)
    callbacks.initialize(thumb.model, fresh, activation=0.0)
    assert_allclose(h.state(thumb.data).cc_length, h.state(fresh).cc_length, rtol=1e-3)
    steps(thumb, 1200, 1.0)
    # Alive: flexed against its 100 deg stop (and settled after the bounce, 0.6 s), the
    # muscle holds its isometric force there (small on the kinematic axis: FL(0.62 Lo) =
    # 0.08), not zero.
    s = h.state(thumb.data)
    expected = h.muscle.steady_force(h.mtu_length(thumb.data), s.activation)
    assert expected > 5.0
    assert_allclose(h.force(thumb.data), expected, rtol=0.05)


def test_a_mujoco_warning_during_a_run_raises_naming_model_time_and_warning(thumb):
    thumb.reset({"ip": 0.3})

    def control(rig, t):
        if t > 0.01:
            rig.data.qvel[0] = math.inf

    with pytest.raises(
        MujocoWarningError,
        match=r"MuJoCo warning mjWARN_BADQVEL in model 'thumb_ip' in the step from "
        r"t=0.0095\d* s \(dt=0.0005 s\): Nan, Inf or huge value in QVEL.*\(MuJoCo reset the data\)",
    ):
        run(thumb, 0.05, stimulation={"fpl": lambda t: 1.0}, control=control)


@pytest.mark.parametrize("which", ["thumb", "wrist"])
def test_the_run_loop_records_what_a_forward_before_each_step_reads(which):
    # run() reads its samples between steps from the data's memory, with no forward of its
    # own; every series must equal, bit for bit, what the bindings read after a forward
    # with the step's inputs (the loop run() replaced), over a run that moves, activates
    # and drives a motor.
    from forearm_sim.muscle.activation import DelayLine

    name, joint = ("fpl", "ip") if which == "thumb" else ("ecrb", "flexion")

    def rig():
        r = Rig.thumb(load="medium") if which == "thumb" else Rig.wrist()
        r.reset({joint: 0.3}, activation=0.2)
        if which == "wrist":
            mjcf.set_servo(r.model, "flexion_motor", kp=50.0, inertia=1e-3)
            mjcf.enable_motor(r.model)
        return r

    t = np.linspace(0.0, 0.2, 41)
    u = DelayLine(0.01).schedule(t, 0.2 + 0.7 * np.sin(20 * t) ** 2)
    motor = "flexion_motor" if which == "wrist" else None

    def control(r, t_end):
        if motor:
            r.data.ctrl[r.model.actuator(motor).id] = 0.3 - t_end

    fast = rig()
    cols = run(fast, 0.1, stimulation={name: u}, control=control)
    fast.close()
    ref, expected = rig(), []
    m, d = ref.model, ref.data
    h = ref.muscles[name]
    q, v = ref.joint(joint)
    for k in range(201):
        t_end = d.time + m.opt.timestep
        d.ctrl[h.stimulation_id] = u(t_end - 0.5 * m.opt.timestep)  # at the step's middle
        control(ref, t_end)
        mujoco.mj_forward(m, d)
        r = callbacks.read(h, d)
        row = [d.time, d.qpos[q], d.qvel[v], d.qacc[v], d.qfrc_constraint[v]]
        row += [d.ctrl[h.stimulation_id], r.activation, r.force, r.cc_length, r.mtu_length]
        expected.append(row)
        if k < 200:
            step_checked(m, d)
    ref.close()
    keys = ["time_s", f"{joint}_angle_rad", f"{joint}_velocity_rad_s"]
    keys += [f"{joint}_acceleration_rad_s2", f"{joint}_constraint_torque_Nm"]
    keys += [f"{name}_{k}" for k in ("stimulation", "activation", "force_N", "cc_length_m")]
    keys += [f"{name}_mtu_length_m"]
    got = np.column_stack([cols[k] for k in keys])
    np.testing.assert_array_equal(got, np.array(expected))
    assert np.ptp(cols[f"{joint}_angle_rad"]) > 0.01 and np.ptp(cols[f"{name}_force_N"]) > 1.0


def test_the_run_loop_refuses_a_bad_stimulation_before_it_starts(thumb):
    thumb.reset({"ip": 0.3})
    with pytest.raises(
        ValueError,
        match=r"stimulation of fpl must be finite and within \[0, 1\], got 1.5 at t = 0.02025 s",
    ):
        run(thumb, 0.05, stimulation={"fpl": lambda t: 1.5 if t > 0.02 else 0.5})
    assert thumb.data.time == 0.0  # nothing was stepped


def test_under_plain_mj_step_a_stimulation_is_clamped_as_mujoco_clamps_a_limited_control(thumb):
    """2.0, inf and 1 + 1e-12 act as 1, -1 as 0 (MuJoCo's rule for ctrlrange 0 1, with
    ctrllimited); the force is not 0 for the step, as it was."""
    h = thumb.muscles["fpl"]
    ends = {}
    for u in (1.0, 2.0, math.inf, 1 + 1e-12, 0.0, -1.0):
        thumb.reset({"ip": 0.3})
        for _ in range(100):
            thumb.data.ctrl[h.stimulation_id] = u
            mujoco.mj_step(thumb.model, thumb.data)
        callbacks.check(thumb.model, thumb.data)
        ends[u] = callbacks.read(h, thumb.data).force
    assert ends[2.0] == ends[math.inf] == ends[1 + 1e-12] == ends[1.0] > 10.0  # N
    assert ends[-1.0] == ends[0.0]


def test_a_bad_stimulation_raises_after_the_step(thumb):
    thumb.reset()
    h = thumb.muscles["fpl"]
    thumb.data.ctrl[h.stimulation_id] = math.nan
    with pytest.raises(
        ValueError, match=r"stimulation of fpl must be finite and within \[0, 1\], got nan"
    ):
        step_checked(thumb.model, thumb.data)
    thumb.data.ctrl[h.stimulation_id] = 0.5
    thumb.data.act[h.act_adr[1]] = -0.01
    with pytest.raises(
        MuscleStateError,
        match=r"impossible state in the step ending at t=.*"
        r"cc_length=-0.01",
    ):
        step_checked(thumb.model, thumb.data)


# --- item 6: integrators, mj_step1/mj_step2 -----------------------------------------------------


def test_rk4_is_refused_at_attach_and_at_the_step(thumb):
    model = mjcf.load_thumb()
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    with pytest.raises(ValueError, match="cannot be integrated with RK4.*use implicitfast"):
        callbacks.attach(model, {"fpl": Musculotendon(fpl())}, reference_qpos={})
    thumb.reset()
    thumb.model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    with pytest.raises(ValueError, match="cannot be integrated with RK4"):
        step_checked(thumb.model, thumb.data)


_NO_FORCE = {
    "rk4": (
        "cannot be integrated with RK4 and exerts no force; use implicitfast",
        "cannot be integrated with RK4",
    ),
    "timestep 0": ("needs a timestep > 0 and exerts no force", "opt.timestep must be > 0"),
    "timestep < 0": ("needs a timestep > 0 and exerts no force", "opt.timestep must be > 0"),
}


@pytest.mark.parametrize("setting", list(_NO_FORCE))
def test_a_setting_the_muscle_cannot_step_is_warned_by_mujoco_and_raised(thumb, setting, caplog):
    """RK4 or a timestep <= 0 set after attach under a plain mj_step: the muscle exerts no
    force, MuJoCo's mjWARN_BADCTRL counts it and mju_warning says why once, at the first
    count, as MuJoCo's own mj_warning does (issue 20, item 5: nothing was printed)."""
    thumb.reset({"ip": 0.3})
    h = thumb.muscles["fpl"]
    if setting == "rk4":
        thumb.model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    else:
        thumb.model.opt.timestep = 0.0 if setting == "timestep 0" else -1e-3
    said, raised = _NO_FORCE[setting]
    with caplog.at_level(logging.WARNING, logger="mujoco"):
        for _ in range(3):
            thumb.data.ctrl[h.stimulation_id] = 0.8
            mujoco.mj_step(thumb.model, thumb.data)
    messages = [r.getMessage() for r in caplog.records if r.name == "mujoco"]
    assert len(messages) == 1, messages
    assert messages[0].startswith(f"forearm-sim: the Hill muscle of actuator {h.rate_ids[0]} ")
    assert said in messages[0]
    warning = thumb.data.warning[mujoco.mjtWarning.mjWARN_BADCTRL]
    assert warning.number == 3 * (4 if setting == "rk4" else 1)  # RK4: four stages a step
    assert warning.lastinfo == h.rate_ids[0]
    assert thumb.data.actuator_force[h.force_id] == 0.0
    with pytest.raises(ValueError, match=raised):
        callbacks.check(thumb.model, thumb.data)


def test_without_a_warning_handler_mujoco_prints_the_muscles_warning(tmp_path):
    """MuJoCo's default for a warning: printed to stderr and appended to MUJOCO_LOG.TXT."""
    code = """
        import mujoco
        from forearm_sim import models
        m = models.load_thumb()
        d = mujoco.MjData(m)
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
        mujoco.mj_step(m, d)
        print("force", d.actuator_force[m.actuator("fpl").id])
    """
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, cwd=tmp_path
    )
    assert out.returncode == 0, out.stderr
    assert "WARNING: forearm-sim: the Hill muscle of actuator" in out.stderr
    assert "cannot be integrated with RK4" in (tmp_path / "MUJOCO_LOG.TXT").read_text()
    assert "force 0.0" in out.stdout


@pytest.mark.parametrize("integrator", ["mjINT_EULER", "mjINT_IMPLICIT", "mjINT_IMPLICITFAST"])
def test_the_other_integrators_take_the_exact_implicit_muscle_step(thumb, integrator):
    thumb.model.opt.integrator = getattr(mujoco.mjtIntegrator, integrator)
    thumb.reset({"ip": thesis.FPL_OPTIMAL_ANGLE})
    thumb.lock("ip_lock", angle=thesis.FPL_OPTIMAL_ANGLE)
    h = thumb.muscles["fpl"]
    steps(thumb, 400, 1.0)
    p = h.muscle.activation
    a = 0.0
    for _ in range(400):
        a = activation_step(a, 1.0, thumb.model.opt.timestep, p.tau_rise, p.tau_fall)
    assert_allclose(h.state(thumb.data).activation, a, rtol=1e-12)


def test_mj_step1_step2_uses_a_stimulation_set_between_them(thumb):
    thumb.reset({"ip": 0.3})
    h = thumb.muscles["fpl"]
    mujoco.mj_step1(thumb.model, thumb.data)
    thumb.data.ctrl[h.stimulation_id] = 1.0  # after step1 (dm_control's legacy_step does this)
    mujoco.mj_step2(thumb.model, thumb.data)
    p = h.muscle.activation
    expected = activation_step(0.0, 1.0, thumb.model.opt.timestep, p.tau_rise, p.tau_fall)
    assert_allclose(h.state(thumb.data).activation, expected, rtol=1e-12)


def test_new_stimulation_reaches_the_first_substep_in_both_legacy_modes():
    from forearm_sim.tasks import thumb as thumb_task

    for legacy in (True, False):
        physics = thumb_task.make_physics("medium")
        physics.legacy_step = legacy
        physics.reset()
        physics.initialize_muscles(0.0)
        physics.forward()
        physics.set_stimulation("fpl", 1.0)
        physics.step()
        h = physics.muscles()[0]
        p = h.muscle.activation
        expected = activation_step(0.0, 1.0, physics.model.opt.timestep, p.tau_rise, p.tau_fall)
        assert_allclose(
            h.state(physics.data.ptr).activation,
            expected,
            rtol=1e-12,
            err_msg=f"legacy_step={legacy}",
        )


# --- several muscles ----------------------------------------------------------------------------

EXTRA = {"flexor": -0.012, "deviator": 0.009}  # fixed tendons: m/rad on flexion, deviation


def _wrist_with(names):
    xml = mjcf.path(mjcf.WRIST).read_text()
    fixed = "".join(
        f'<fixed name="{n}"><joint joint="{j}" coef="{EXTRA[n]}"/></fixed>'
        for n, j in (("flexor", "flexion"), ("deviator", "deviation"))
        if n in names
    )
    spec = mujoco.MjSpec.from_string(xml.replace("<tendon>", "<tendon>" + fixed, 1))
    for shipped in registry.names(registry.Model.WRIST):  # keep only the named ones
        if shipped not in names:
            callbacks.remove_muscle(spec, shipped)
    for n in names:
        if n != "ecrb":
            callbacks.add_muscle(spec, n)
    model = spec.compile()
    muscles = {n: Musculotendon(fpl(), "methods") for n in names if n != "ecrb"}
    callbacks.attach(model, muscles, reference_qpos={})
    return model


def test_several_muscles_on_one_model_step_each_as_it_would_alone():
    names = ("ecrb", "flexor", "deviator")
    stim = {"ecrb": 0.7, "flexor": 1.0, "deviator": 0.4}
    t = np.arange(600) * 5e-4
    qpos = np.stack([0.3 * np.sin(7 * t), 0.2 * np.sin(5 * t + 1)], axis=1)
    qvel = np.gradient(qpos, t, axis=0)

    def simulate(model):
        data = mujoco.MjData(model)
        callbacks.initialize(model, data)
        hs = callbacks.muscles_of(model)
        for k in range(t.size):
            data.qpos[:], data.qvel[:] = qpos[k], qvel[k]  # the same tendon lengths for all
            for h in hs:
                data.ctrl[h.stimulation_id] = stim[h.name]
            step_checked(model, data)
        return {h.name: h.state(data) for h in hs}

    together = simulate(_wrist_with(names))
    assert len(together) == 3
    for n in names:
        alone = simulate(_wrist_with((n,)))
        assert together[n] == alone[n], n
        assert together[n].activation > 0.3


def test_mujoco_rollout_on_two_threads_equals_a_serial_loop(thumb):
    from mujoco import rollout

    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    states = []
    for q in (0.0, 0.2, 0.4, 0.6):
        thumb.reset({"ip": q})
        s = np.empty(mujoco.mj_stateSize(thumb.model, spec))
        mujoco.mj_getState(thumb.model, thumb.data, s, spec)
        states.append(s)
    control = np.zeros((1, 200, thumb.model.nu))
    control[..., thumb.muscles["fpl"].stimulation_id] = 1.0
    with rollout.Rollout(nthread=2) as r:
        datas = [mujoco.MjData(thumb.model) for _ in range(2)]
        threaded, _ = r.rollout(thumb.model, datas, np.array(states), control)
    for k, s in enumerate(states):
        mujoco.mj_setState(thumb.model, thumb.data, s, spec)
        for _ in range(200):
            thumb.data.ctrl[:] = control[0, 0]
            mujoco.mj_step(thumb.model, thumb.data)
        final = np.empty_like(s)
        mujoco.mj_getState(thumb.model, thumb.data, final, spec)
        np.testing.assert_array_equal(threaded[k, -1], final)
    assert threaded[0, -1, 1 + thumb.model.nq + thumb.model.nv + 1] > 0.5  # activation rose


# --- item 5: stable at the steps people use -----------------------------------------------------


def _maximal_contraction(load, dt, duration=0.35):
    from forearm_sim.coupling.simulation import stimulation_schedule
    from forearm_sim.experiments import mujoco_runs as X

    time, stim = X.maximal_stimulation(duration)
    rig = Rig.thumb(load=load, activation="methods", timestep=dt)
    try:
        rig.reset({"ip": 0.0})
        u = stimulation_schedule(time, stim, rig.muscles["fpl"].muscle.activation.delay)
        cols = run(rig, duration, stimulation={"fpl": u})  # raises on any MuJoCo warning
    finally:
        rig.close()
    return cols["time_s"], cols["ip_angle_rad"], cols["fpl_force_N"]


@pytest.mark.parametrize("load", ["none", "small", "medium", "large"])
def test_2_ms_steps_are_stable_under_a_maximal_contraction(load):
    # Full extension to the range limit and against it at full activation; on the bare
    # phalanx (7.5e-7 kg m^2) the explicit coupling went unstable here. The comparison
    # runs until the reference reaches the 100 deg stop: how the phalanx bounces off the
    # hard stop depends on the step (MuJoCo stiffens a limit to no less than two steps),
    # so after it the check is that the run stays bounded at the stop. On the bare
    # phalanx (its muscle-phalanx period 4.4 ms) the stop is not resolved from ~1.6 ms
    # steps: the force chatters against it, with this step and with the first-order one
    # before it (total variation 5-9x the reference's at 1.6-2.4 ms, measured for both:
    # at 2 ms the first-order step happened to stay smooth, at 1.6, 1.8, 2.2 and 2.4 ms it
    # chattered). At 2 ms this step overshoots the stop by 6.7 deg (the first-order one
    # by 2.3 deg; 105 deg was this test's bound for it): bound 108 deg.
    t_ref, angle_ref, _ = _maximal_contraction(load, 2.5e-4)
    t, angle, force = _maximal_contraction(load, 2e-3)
    assert np.all(np.isfinite(force)) and np.all(force >= 0.0)
    stop = t_ref[np.argmax(angle_ref >= math.radians(99.0))]
    free = t < stop
    assert np.max(np.abs(angle[free] - np.interp(t[free], t_ref, angle_ref))) < 0.1
    assert math.radians(80) < angle[~free].min() and angle.max() < math.radians(108)
    assert angle[-1] > math.radians(90)


@functools.cache
def _reference_contraction(load):
    return _maximal_contraction(load, 5e-5)


# Largest force error at 1 ms until the reference reaches 90 deg (before the range-limit
# impact), as a share of the reference's peak force: the goal is 1 %; measured 0.40 /
# 0.66 / 0.37 / 0.19 % (0.5 ms: 0.10 / 0.17 / 0.09 / 0.05 %). Before the second-order
# muscle step and the midpoint stimulation: 0.39 / 9.2 / 7.0 / 4.9 %, first order.
ONE_MS_FORCE_ERROR = 0.01


@pytest.mark.parametrize("load", ["none", "small", "medium", "large"])
def test_force_error_at_1_ms_within_1_percent_of_a_fine_reference_and_second_order(load):
    t_ref, angle_ref, f_ref = _reference_contraction(load)
    stop = t_ref[np.argmax(angle_ref >= math.radians(90.0))]
    errors = []
    for dt in (1e-3, 5e-4):
        t, _, force = _maximal_contraction(load, dt)
        sel = t <= stop
        errors.append(np.max(np.abs(force[sel] - np.interp(t[sel], t_ref, f_ref))) / f_ref.max())
    assert errors[0] < ONE_MS_FORCE_ERROR
    assert 3.2 < errors[0] / errors[1] < 5.0  # second order


def test_run_holds_each_stimulation_at_its_steps_middle(thumb):
    """The run loop's input over the step from t is u(t + dt/2) (second order); the
    stimulation column of row k is what the step from t_k used."""
    from forearm_sim.coupling.simulation import Schedule

    t = np.linspace(0.0, 0.1, 11)
    u = Schedule(t, np.clip(10.0 * t, 0.0, 1.0))
    thumb.reset({"ip": 0.2})
    cols = run(thumb, 0.02, stimulation={"fpl": u})
    dt = thumb.model.opt.timestep
    assert_allclose(cols["fpl_stimulation"][:-1], u(cols["time_s"][:-1] + 0.5 * dt), rtol=1e-12)


@pytest.mark.parametrize("timestep", [0.032, 0.0, -5e-4, math.nan, math.inf])
def test_a_rig_refuses_a_timestep_its_muscles_cannot_follow(timestep):
    # At 32 ms the thumb ran 36-39 deg past its 100 deg stop with no MuJoCo warning: a
    # silent wrong answer, so Rig refuses steps above the 16 ms the README measures.
    from forearm_sim.errors import ParameterError

    with pytest.raises(ParameterError, match=r"timestep must be > 0 and at most 0.016 s"):
        Rig.thumb(timestep=timestep)


def test_a_rig_takes_the_largest_measured_timestep():
    rig = Rig.wrist(timestep=0.016)
    try:
        assert rig.model.opt.timestep == 0.016
    finally:
        rig.close()


# --- issue 20, items 1-2: no silent inert muscle; nothing rests on MuJoCo's global slots ---


def _python(code: str) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter (nothing of forearm-sim imported before it)."""
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True, text=True, cwd=tempfile.gettempdir(),
    )  # fmt: skip


def test_the_models_alone_step_their_muscles_under_plain_mj_step():
    out = _python("""
        import mujoco
        from forearm_sim import models
        m = models.load_thumb(load="medium"); d = mujoco.MjData(m)
        d.ctrl[m.actuator("fpl_stimulation").id] = 0.8
        for _ in range(400):
            mujoco.mj_step(m, d)
        print(d.actuator_force[m.actuator("fpl").id])
    """)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout) < -1.0  # N: the muscle pulls (it was 0, inert)


def test_without_forearm_sim_a_model_file_does_not_load():
    """A model names its plugin: where forearm-sim has not registered it, loading fails
    loudly instead of stepping an inert muscle (the callbacks' failure mode)."""
    out = _python(f"""
        import mujoco
        try:
            mujoco.MjModel.from_xml_path({str(mjcf.path("thumb_ip.xml"))!r})
        except ValueError as exc:
            print("refused:", exc)
        import forearm_sim.models
        m = mujoco.MjModel.from_xml_path({str(mjcf.path("thumb_ip.xml"))!r})
        print("loaded", m.nplugin)
    """)
    assert out.returncode == 0, out.stderr
    assert "refused: XML Error: plugin forearm_sim.hill not found" in out.stdout
    assert "loaded 1" in out.stdout


def test_c_callbacks_set_before_import_or_written_into_the_globals_change_nothing():
    """Another library's native callbacks in MuJoCo's global slots, set before forearm-sim
    was imported or written into the globals by C code: the muscle's run is the same."""
    out = _python("""
        import ctypes
        import mujoco
        c = ctypes
        signature = c.CFUNCTYPE(c.c_double, c.c_void_p, c.c_void_p, c.c_int)
        other = signature(lambda m, d, i: 7.0)  # another library's native callback, first
        mujoco.set_mjcb_act_bias(other)
        from forearm_sim.coupling import callbacks
        from forearm_sim.coupling.simulation import Rig, run
        def peak():
            rig = Rig.thumb(load="medium")
            try:
                return run(rig, 0.1, stimulation={"fpl": lambda t: 0.5})["fpl_force_N"].max()
            finally:
                rig.close()
        with_bias = peak()
        mujoco.set_mjcb_act_bias(None)
        slot = c.c_void_p.in_dll(callbacks._LIBRARY, "mjcb_act_dyn")
        slot.value = c.cast(other, c.c_void_p).value  # C code writing the global
        with_dyn = peak()
        slot.value = None
        print(float(with_bias), float(with_dyn), float(peak()))
    """)
    assert out.returncode == 0, out.stderr
    with_bias, with_dyn, alone = (float(x) for x in out.stdout.split())
    assert with_bias == with_dyn == alone > 1.0  # N


def test_a_model_pointing_at_another_plugin_slot_is_refused_before_it_steps():
    """A model stores its plugin's slot in MuJoCo's table, a number of one process (an MJB
    pickle from a process that registered other plugins first would point elsewhere)."""
    rig = Rig.thumb()
    try:
        instance = rig.model.actuator_plugin[rig.model.actuator("fpl_activation").id]
        rig.model.plugin[instance] = callbacks.PLUGIN_SLOT - 1
        with pytest.raises(RuntimeError, match=r"'fpl_activation' is an instance of the plugin"):
            run(rig, 0.01, stimulation={"fpl": lambda t: 0.5})
        with pytest.raises(RuntimeError, match=r"forearm_sim.hill' is at slot"):
            callbacks.check(rig.model, rig.data)
        assert rig.data.time == 0.0
    finally:
        rig.model.plugin[instance] = callbacks.PLUGIN_SLOT
        rig.close()


def test_a_foreign_callback_set_mid_task_changes_nothing():
    """Replacing only mjcb_act_dyn froze the callbacks' force (-115.5 N held at u = 0)."""
    from forearm_sim import tasks

    envs = [tasks.load("thumb_inertia_medium", task_kwargs={"random": 1}) for _ in range(2)]
    for env in envs:
        env.reset()
        for _ in range(20):  # past the 50 ms delay
            env.step([1.0])

    def other(m, d, i):  # writes every rate, as a higher-order mjcb_act_dyn may
        d.act_dot[:] = 0.5
        return 0.5

    mujoco.set_mjcb_act_dyn(other)
    try:
        envs[0].step([0.0])
    finally:
        mujoco.set_mjcb_act_dyn(None)
    envs[1].step([0.0])
    a, b = (e.physics for e in envs)
    np.testing.assert_array_equal(a.data.act, b.data.act)  # the delay line's too
    assert a.delay_line("fpl").size == 10
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    assert a.muscle_force("fpl") == b.muscle_force("fpl") != 0.0


def test_a_disabled_actuator_group_takes_the_muscles_force_away():
    """The plugin writes the force after MuJoCo's own loop, which skips a disabled
    actuator: a disabled force actuator must exert nothing (it pulled -51.6 N)."""
    rig = Rig.thumb(load="medium")
    try:
        rig.reset({"ip": 0.3}, activation=0.5)
        fid = rig.muscles["fpl"].force_id
        free = copy.copy(rig.data)
        mujoco.mj_step(rig.model, free)
        assert free.actuator_force[fid] < -10.0  # N
        rig.model.opt.disableactuator |= 1 << int(rig.model.actuator_group[fid])
        mujoco.mj_step(rig.model, rig.data)
        assert rig.data.actuator_force[fid] == 0.0
        assert np.all(rig.data.qfrc_actuator == 0.0)
    finally:
        rig.close()


def test_a_delayed_stimulation_actuator_is_refused_at_attach():
    """MuJoCo 4.1's actuator delay would not reach the muscle, which reads the ctrl."""
    model = mjcf.load_thumb()
    model.actuator_delay[model.actuator("fpl_stimulation").id] = 0.02
    with pytest.raises(ValueError, match="actuator fpl_stimulation: delay must be 0"):
        callbacks.attach(model, {"fpl": Musculotendon(fpl())})


def test_a_geared_force_actuator_is_refused_at_attach():
    """A gear of 2 doubled the joint torque unchecked."""
    model = mjcf.load_thumb()
    model.actuator_gear[model.actuator("fpl").id, 0] = 2.0
    with pytest.raises(ValueError, match=r"actuator 'fpl': gear must be 1 .*got 2"):
        callbacks.attach(model, {"fpl": Musculotendon(fpl())})


def test_a_plain_mj_step_loop_with_the_midpoint_stimulation_is_run():
    """docs/mujoco.md's plain loop (ctrl = u(t + dt/2 - delay) before each mj_step) gives
    run()'s forces, so run()'s 1 ms accuracy is the plain user's; ctrl = u(t - delay), at
    the step's start, is first order and several times worse."""
    from forearm_sim.coupling.simulation import stimulation_schedule
    from forearm_sim.experiments import mujoco_runs as X

    time, u = X.maximal_stimulation(0.35)
    model = mjcf.load_thumb(load="medium")
    model.opt.timestep = dt = 1e-3
    delay = registry.muscle("fpl").musculotendon().activation.delay
    fid, sid = model.actuator("fpl").id, model.actuator("fpl_stimulation").id
    plain = {}
    for name, shift in (("middle", dt / 2), ("start", 0.0)):
        data = mujoco.MjData(model)
        forces = []
        while data.time < 0.35 - dt / 2:
            data.ctrl[sid] = np.interp(data.time + shift - delay, time, u)
            mujoco.mj_step(model, data)
            forces.append(-data.actuator_force[fid])
        plain[name] = np.array(forces)
    rig = Rig.thumb(load="medium", activation="methods", timestep=dt)  # the file's muscle
    try:
        rig.reset({"ip": 0.0})
        sched = stimulation_schedule(time, u, rig.muscles["fpl"].muscle.activation.delay)
        cols = run(rig, 0.35, stimulation={"fpl": sched})
    finally:
        rig.close()
    np.testing.assert_allclose(plain["middle"], cols["fpl_force_N"][:-1], rtol=0, atol=1e-12)
    t_ref, angle_ref, f_ref = _reference_contraction("medium")
    stop = t_ref[np.argmax(angle_ref >= math.radians(90.0))]
    t = cols["time_s"][:-1]
    sel = t <= stop

    def error(f):
        return np.max(np.abs(f[sel] - np.interp(t[sel], t_ref, f_ref))) / f_ref.max()

    assert error(plain["middle"]) < ONE_MS_FORCE_ERROR
    assert error(plain["start"]) > 4 * error(plain["middle"])


def test_muscles_attached_to_a_spec_survive_compile_xml_recompile_and_copy():
    """Issue 20 item 3: a muscle attached to a compiled model is not in its spec (the
    spec's compile, XML and recompile reverted to the file's muscle: 28 N off a 38 N
    peak); attach_spec puts it in the spec itself."""
    stronger = Musculotendon(fpl().replace(max_isometric_force=1.5 * fpl().max_isometric_force))

    def peak(model):
        data = mujoco.MjData(model)
        h = callbacks.muscle(model, "fpl")
        best = 0.0
        for _ in range(300):
            data.ctrl[h.stimulation_id] = 1.0
            mujoco.mj_step(model, data)
            best = max(best, callbacks.read(h, data).force)
        callbacks.check(model, data)
        return best

    reference = mjcf.load_thumb(load="large")
    callbacks.attach(reference, {"fpl": stronger}, reference_qpos={"ip": thesis.FPL_OPTIMAL_ANGLE})
    spec = mjcf.thumb_spec(load="large")
    callbacks.attach_spec(spec, {"fpl": stronger}, reference_qpos={"ip": thesis.FPL_OPTIMAL_ANGLE})
    expected = peak(reference)
    assert expected > peak(mjcf.load_thumb(load="large")) + 5.0  # the change shows
    model = spec.compile()
    data = mujoco.MjData(model)
    spec.recompile(model, data)
    assert peak(model) == expected
    assert peak(spec.copy().compile()) == expected
    # XML keeps the muscle's numbers exactly and the geometry to MuJoCo's 6 digits.
    assert peak(mujoco.MjModel.from_xml_string(spec.to_xml())) == pytest.approx(expected, rel=1e-9)
